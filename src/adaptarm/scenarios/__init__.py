"""Named studies (``adaptarm run SCENARIO``)."""

from __future__ import annotations

from ..errors import ParameterError
from .base import Scenario, Setup, parse_assignments, settings_hash
from .qarm_ch5 import CASES, FIDELITY_LEVELS, QArmScenario, QArmSettings
from .thesis_ch4 import ThesisCh4, ThesisCh4Settings

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (ThesisCh4(), *(QArmScenario(c) for c in CASES))}


def get_scenario(name: str) -> Scenario:
    """The registered scenario called ``name``."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError("scenario", f"unknown scenario {name!r}; available: {', '.join(SCENARIOS)}") from None


__all__ = [
    "CASES", "FIDELITY_LEVELS", "QArmScenario", "QArmSettings", "SCENARIOS", "Scenario", "Setup", "ThesisCh4", "ThesisCh4Settings", "get_scenario", "parse_assignments",
    "settings_hash",
]
