"""What the chapter 4 and chapter 5 reports share: the metric rows and the perfect-tracking integrals
of a scenario (the chapters import this module, never each other)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from ..analysis.perfect_tracking import TorqueIntegrals, perfect_tracking_integrals
from ..scenarios import get_scenario, settings_hash

ROWS = ("int e1^2 dt", "int e2^2 dt", "int tau1^2 dt", "int tau2^2 dt")


_PERFECT_CACHE: dict[str, TorqueIntegrals] = {}


def perfect_tracking_for(
    scenario_name: str, overrides: dict[str, Any], controller: str, t_final: float | None = None
) -> TorqueIntegrals:
    """Perfect-tracking torque integrals of one scenario's true plant, trajectory and effectiveness.

    Parameters
    ----------
    scenario_name : str
        Registered scenario (``thesis-ch4``, ``qarm-<case>``).
    overrides : dict
        The run's ``--set`` overrides (plant, trajectory, effectiveness and horizon come from them).
    controller : str
        The run's controller, to build its setup.  The integrals do not depend on it, and results are
        cached per scenario, overrides and horizon, so the three controllers of a case share them.
    t_final : float, optional
        Horizon [s]; default: the settings' ``t_final``.

    Returns
    -------
    TorqueIntegrals
        See :func:`adaptarm.analysis.perfect_tracking.perfect_tracking_integrals`.
    """
    scenario = get_scenario(scenario_name)
    settings = scenario.settings(overrides)
    horizon = float(settings.t_final) if t_final is None else float(t_final)  # type: ignore[attr-defined]
    key = json.dumps([scenario_name, settings_hash(settings), horizon])
    if key not in _PERFECT_CACHE:
        setup = scenario.build(settings, controller)
        _PERFECT_CACHE[key] = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, horizon)
    return _PERFECT_CACHE[key]


def perfect_tracking_rows(perfect: TorqueIntegrals, columns: list[str], joints: tuple[str, ...]) -> list[dict[str, Any]]:
    """Table rows of the perfect-tracking integrals, applied then commanded, one per joint.

    Parameters
    ----------
    perfect : TorqueIntegrals
        The integrals over the run length.
    columns : list of str
        The table's value columns; those ending in ``ours`` get the integral (the same in each: it
        depends on plant, trajectory and effectiveness only), the thesis's get NaN (it has none).
    joints : tuple of str
        Joint names for the row labels.

    Returns
    -------
    list of dict
        Rows with a ``metric`` label and one entry per column.
    """
    rows = []
    for kind in ("applied", "commanded"):
        values = getattr(perfect, kind)
        for j, joint in enumerate(joints):
            row: dict[str, Any] = {"metric": f"perfect tracking: int tau{j + 1}^2 dt, {kind} ({joint})"}
            for col in columns:
                row[col] = float(values[j]) if col.endswith("ours") else np.nan
            rows.append(row)
    return rows
