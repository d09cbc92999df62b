"""Replaying a log in simulation: closed loop (the same controller and reference on the simulated
plant) and open loop (the logged commanded torque fed to the simulated plant through its actuator
chain, which isolates the plant model's error from the controller's).

Both start from the log's first state, at the log's sample rate and for its duration, with the
scenario's settings (the log's own unless told otherwise).  The closed-loop reference is the one the
run used: a hardware run's soft start onto the scenario's trajectory, a simulation's trajectory, or,
for an imported file, its logged ``qd``, ``dqd`` as a table (accelerations by differences, said).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..laws.controllers import Playback
from ..scenarios import get_scenario
from ..simulation.result import SimulationResult
from ..simulation.simulator import simulate
from ..trajectories.trajectories import SampledTrajectory, SoftStart, Trajectory


@dataclass(frozen=True)
class ReplayBasis:
    """What a replay of one log runs: scenario, settings, controller, the closed-loop reference and
    what it is (``reference_kind``)."""

    scenario: Any
    settings: Any
    controller: str
    reference: Trajectory
    reference_kind: str


def logged_run(log: SimulationResult) -> tuple[str | None, str | None, dict[str, Any]]:
    """``(scenario, controller, settings)`` of the run ``log`` records (None where it does not say)."""
    cfg = log.meta.get("config")
    if isinstance(cfg, dict):  # a hardware log or an import
        return cfg.get("scenario"), cfg.get("controller"), dict(cfg.get("settings") or {})
    settings = log.meta.get("settings")
    return log.meta.get("scenario"), log.meta.get("controller"), dict(settings) if isinstance(settings, dict) else {}


def replay_basis(log: SimulationResult, against: str | None = None, overrides: dict[str, Any] | None = None,
                 controller: str | None = None) -> ReplayBasis:
    """The scenario, settings and reference a replay of ``log`` uses.

    ``against``: the scenario to replay on (default: the log's); ``overrides``: settings changed from the
    log's (e.g. ``{"fidelity": "sensing"}``); ``controller``: default the log's."""
    logged, logged_controller, settings = logged_run(log)
    name = against or logged
    if not name:
        raise ParameterError("--against", "the log does not say which scenario it ran: name one")
    scenario = get_scenario(name)
    ctrl = controller or logged_controller
    if not ctrl:
        raise ParameterError("--controller", "the log does not say which controller ran: name one")
    scenario.check_controller(ctrl)
    t = np.asarray(log.t, float)
    if t.shape[0] < 2:
        raise ParameterError("LOG", "has fewer than 2 samples: nothing to replay")
    for label, values in (("q", log.q), ("dq", log.dq), ("t", t)):
        if not np.all(np.isfinite(values)):
            raise ParameterError("LOG", f"its {label} has non-finite samples: the comparison with a replay needs every one")
    h = float(np.median(np.diff(t)))
    if not (h > 0 and np.all(np.abs(np.diff(t) - h) <= 1e-6 * max(h, 1e-12) + 1e-9)):
        raise ParameterError("LOG", "its samples are not on an even grid: a replay runs at one sample rate")
    if abs(t[0]) > 1e-9:
        raise ParameterError("LOG", f"starts at t = {t[0]:g} s, not 0: a replay starts where the run started")
    # the log's settings where it ran this scenario (only those the scenario takes: a summary holds more)
    fixed = scenario.fixed_settings()
    own = ({k: v for k, v in settings.items() if k in scenario.settings_model.model_fields and k not in fixed}
           if name == logged else {})
    for key in ("rate_hz", "t_final", "record_every", "record_dt", "mode"):
        if key in (overrides or {}):  # checked before the log's own enter ``stated``
            raise ParameterError(key, "is the log's own in a replay (its sample rate, duration, recording and mode)")
    # the log's rate and duration; the settings' own numbers where they agree to round-off (1 / h of a
    # time grid is not the rate it was made from, and a sensor's rounding would amplify the difference);
    # a trace that kept one sample in k ran at k times its grid's rate
    stated = {**own, **(overrides or {})}
    every = stated.get("record_every", 1)
    every = int(every) if isinstance(every, int) and every >= 1 else 1
    rate, duration = every / h, float(t[-1])
    if isinstance(stated.get("rate_hz"), int | float) and abs(stated["rate_hz"] - rate) <= 1e-6 * rate:
        rate = float(stated["rate_hz"])
    elif every > 1:
        raise ParameterError("LOG", f"keeps one sample in {every} but its grid does not match its rate_hz")
    if isinstance(stated.get("t_final"), int | float) and abs(stated["t_final"] - duration) <= 1e-9 * max(duration, 1.0):
        duration = float(stated["t_final"])
    merged = {**stated, "rate_hz": rate, "t_final": duration}
    s = scenario.settings(merged)
    setup = scenario.build(s, ctrl)
    if setup.model.n_joints != log.n_joints:
        raise ParameterError("--against", f"{scenario.name!r} has {setup.model.n_joints} joints, the log {log.n_joints}")
    filled = (log.meta.get("import") or {}).get("filled", {})
    cfg = log.meta.get("config") or {}
    if log.meta.get("mode") == "hardware" and "qd" not in filled and "import" not in log.meta:
        # tabulated at the samples (the loop evaluates a reference only there): the same values, compiled
        soft = SoftStart(setup.trajectory, log.q[0], float(cfg.get("soft_start", 0.0)))
        reference: Trajectory = SampledTrajectory(t, *soft.evaluate_many(t))
        kind = f"the scenario's trajectory, soft-started from the logged first pose over {cfg.get('soft_start', 0.0):g} s"
    elif "import" in log.meta and "qd" not in filled:
        if "dqd" in filled:  # the file's qd with the scenario's dqd would not be one reference
            reference = SampledTrajectory(t, log.qd, np.gradient(log.qd, t, axis=0))
            kind = "the logged qd as a table (dqd and ddqd by differences)"
        else:
            reference = SampledTrajectory(t, log.qd, log.dqd)
            kind = "the logged qd, dqd as a table (ddqd by differences)"
    else:
        reference = setup.trajectory
        kind = "the scenario's trajectory"
    return ReplayBasis(scenario, s, ctrl, reference, kind)


def replay(log: SimulationResult, basis: ReplayBasis, mode: str) -> SimulationResult:
    """The log replayed on ``basis``'s simulated plant: ``mode`` ``"closed"`` (its controller and
    reference) or ``"open"`` (:class:`~adaptarm.laws.controllers.Playback` of the logged torque)."""
    if mode not in ("closed", "open"):
        raise ParameterError("mode", f"must be 'closed' or 'open', got {mode!r}")
    setup = basis.scenario.build(basis.settings, basis.controller)
    q0, dq0 = np.asarray(log.q[0], float), np.asarray(log.dq[0], float)
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(dq0))):
        raise ParameterError("LOG", "its first q, dq are not finite: a replay starts there")
    meta = {"scenario": basis.scenario.name, "replay": mode, "reference": basis.reference_kind}
    if mode == "closed":
        ctrl, traj = setup.controller, basis.reference
    else:
        if setup.options.mode != "sampled":
            raise ParameterError("mode", "an open-loop replay plays the log's torque sample by sample: it needs "
                                         "sampled mode (the log ran in continuous mode)")
        if setup.options.record_every != 1:
            raise ParameterError("LOG", f"keeps one sample in {setup.options.record_every}: the torque between them, "
                                        "which an open-loop replay plays back, is not in it")
        tau = np.asarray(log.tau, float)
        if not np.all(np.isfinite(tau)):
            raise ParameterError("LOG", "its commanded torque has non-finite samples: it cannot be played back")
        ctrl = Playback(setup.controller.model, tau, mu=setup.controller.mu)
        traj = basis.reference
    return simulate(setup.model, ctrl, traj, setup.effectiveness, q0, dq0, setup.options, meta,
                    sensor=setup.sensor, limits=setup.limits)
