"""Named studies (``adaptarm run SCENARIO``), their settings blocks, and the registries of scenarios
and controllers that user code and plugins extend (:mod:`.registry`, :mod:`.controllers`)."""

from __future__ import annotations

from .base import Scenario, Setup, parse_assignments, settings_hash
from .blocks import (
    ControllerBlock,
    EffectivenessBlock,
    NonNegative,
    NonNegativeVector,
    Positive,
    PositiveVector,
    SettingsBlock,
    SettingsWarning,
    SimulationBlock,
)
from .controllers import (
    adaptive_gains,
    build_controller,
    compose_settings,
    controller_names,
    controller_settings,
    estimator_gains,
    register_controller,
    unregister_controller,
)
from .qarm_ch5 import CASES, FIDELITY_LEVELS, QArmScenario, QArmSettings
from .registry import (
    SCENARIOS,
    all_scenarios,
    get_scenario,
    register_scenario,
    unregister_scenario,
)
from .thesis_ch4 import ThesisCh4, ThesisCh4Settings
from .urdf_arm import UrdfArmScenario, UrdfArmSettings, shipped_scenarios

for _scenario in (ThesisCh4(), *(QArmScenario(c) for c in CASES), *shipped_scenarios()):
    register_scenario(_scenario, built_in=True)

__all__ = [
    "CASES",
    "FIDELITY_LEVELS",
    "SCENARIOS",
    "ControllerBlock",
    "EffectivenessBlock",
    "NonNegative",
    "NonNegativeVector",
    "Positive",
    "PositiveVector",
    "QArmScenario",
    "QArmSettings",
    "UrdfArmScenario",
    "UrdfArmSettings",
    "Scenario",
    "SettingsBlock",
    "SettingsWarning",
    "Setup",
    "SimulationBlock",
    "ThesisCh4",
    "ThesisCh4Settings",
    "adaptive_gains",
    "all_scenarios",
    "build_controller",
    "compose_settings",
    "controller_names",
    "controller_settings",
    "estimator_gains",
    "get_scenario",
    "parse_assignments",
    "register_controller",
    "register_scenario",
    "settings_hash",
    "unregister_controller",
    "unregister_scenario",
]
