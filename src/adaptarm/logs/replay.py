"""Replaying a log in simulation: closed loop (the same controller and reference on the simulated
plant) and open loop (the logged commanded torque fed to the simulated plant through its actuator
chain, which isolates the plant model's error from the controller's).

Both start from the log's first state, at the log's sample rate and for its duration, with the
scenario's settings (the log's own unless told otherwise).  The closed-loop reference is the one the
run used: a hardware run's soft start onto the scenario's trajectory, a simulation's trajectory, or,
for an imported file, its logged ``qd``, ``dqd`` as a table (accelerations by differences, said).

A hardware log whose time has gaps (a paced run skipped the cycles whose deadlines had passed; the
arm held the last duty over them) is replayed as it ran: on the sim backend, through the runner, with
the same cycles skipped (:func:`adaptarm.hardware.runner.run`'s ``skip``).  So in both modes the plant
holds the last duty across each gap, the law (closed loop) or the playback of the logged torque (open
loop) runs only at the logged cycles, and the actuator chain only where it ran.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..laws.controllers import Playback
from ..scenarios import get_scenario
from ..simulation.result import SimulationResult
from ..simulation.simulator import simulate
from ..trajectories.trajectories import SampledTrajectory, SoftStart, Trajectory
from .grid import SampleGrid, sample_grid


@dataclass(frozen=True)
class ReplayBasis:
    """What a replay of one log runs: scenario, settings, controller, the closed-loop reference and
    what it is (``reference_kind``), and the log's time grid (``grid``: its skipped cycles, if any)."""

    scenario: Any
    settings: Any
    controller: str
    reference: Trajectory
    reference_kind: str
    grid: SampleGrid | None = field(default=None, repr=False)

    @property
    def skips(self) -> dict[int, int]:
        """``{first skipped cycle: how many}`` of the log's gaps (empty: none)."""
        return self.grid.skips() if self.grid is not None else {}

    def gap_handling(self) -> str | None:
        """What the replays do about the log's gaps, in a sentence (None: it has none)."""
        if not self.skips or self.grid is None:
            return None
        return (f"the log has {self.grid.describe()} (a paced run's missed deadlines): both replays run on the sim "
                "backend through the runner and skip the same cycles, so the plant holds the last duty across "
                "each gap and the law (closed loop) or the logged torque (open loop) acts only at the logged "
                "cycles, as on the arm; their delivered torque is read from the current, as the log's is")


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
    grid = sample_grid(t, 1e-6)
    h = grid.period
    native_hardware = log.meta.get("mode") == "hardware" and "import" not in log.meta
    if grid.skipped and not native_hardware:
        raise ParameterError("LOG", f"its time has {grid.describe()}: a replay follows the skipped cycles of an "
                                    "adaptarm hardware log (the arm held its last duty over them), but what ran in the "
                                    "gaps of this record is not known; cut it at a gap or resample it")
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
        # tabulated at the samples (the loop evaluates a reference only there): the same values, compiled;
        # a log with gaps is replayed by the runner, which soft-starts the trajectory itself
        soft = SoftStart(setup.trajectory, log.q[0], float(cfg.get("soft_start", 0.0)))
        reference: Trajectory = soft if grid.skipped else SampledTrajectory(t, *soft.evaluate_many(t))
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
    return ReplayBasis(scenario, s, ctrl, reference, kind, grid)


def replay(log: SimulationResult, basis: ReplayBasis, mode: str) -> SimulationResult:
    """The log replayed on ``basis``'s simulated plant: ``mode`` ``"closed"`` (its controller and
    reference) or ``"open"`` (:class:`~adaptarm.laws.controllers.Playback` of the logged torque)."""
    if mode not in ("closed", "open"):
        raise ParameterError("mode", f"must be 'closed' or 'open', got {mode!r}")
    if basis.skips:
        return _replay_with_skips(log, basis, mode)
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


def _replay_with_skips(log: SimulationResult, basis: ReplayBasis, mode: str) -> SimulationResult:
    """A hardware log with skipped cycles replayed as it ran: the runner, unpaced, on the sim backend of
    ``basis`` (the plant stepped by the simulator's own loop functions), skipping the log's cycles; the
    closed loop runs the controller, the open loop plays the logged torque back one row per cycle run.
    Its supervisor only stops a replay that stops making sense (non-finite readings or commands)."""
    import tempfile

    from ..actuators.chain import PWMActuation
    from ..hardware.backends import SimBackend
    from ..hardware.config import parse_config
    from ..hardware.log import read_log_table, result_from_table
    from ..hardware.runner import run

    setup = basis.scenario.build(basis.settings, basis.controller)
    if not isinstance(setup.effectiveness, PWMActuation):
        raise ParameterError("LOG", "has skipped cycles, which a replay follows on the sim backend: that needs the PWM "
                                    "actuator chain (fidelity motor or above)")
    q0, dq0 = np.asarray(log.q[0], float), np.asarray(log.dq[0], float)
    controller = setup.controller
    if mode == "open":
        tau = np.asarray(log.tau, float)
        if not np.all(np.isfinite(tau)):
            raise ParameterError("LOG", "its commanded torque has non-finite samples: it cannot be played back")
        controller = Playback(setup.controller.model, tau, mu=setup.controller.mu)
    setup = dataclasses.replace(setup, controller=controller, q0=q0, dq0=dq0)
    logged = log.meta.get("config") or {}
    n = setup.model.n_joints
    fixed = basis.scenario.fixed_settings()  # the scenario's own (a case's), refused as settings
    settings = {k: v for k, v in basis.settings.model_dump(mode="json", exclude_unset=True).items() if k not in fixed}
    cfg = parse_config({
        "scenario": basis.scenario.name, "controller": basis.controller, "settings": settings,
        "duration": float(log.t[-1]),
        "soft_start": float(logged.get("soft_start", 0.0)), "engine": logged.get("engine", "auto"),
        "supervisor": {"joint_lower_deg": [-1e6] * n, "joint_upper_deg": [1e6] * n, "position_margin_deg": 0.0,
                       "speed_limit": None, "pwm_cap": 1.0, "frozen_cycles": None, "max_missed_in_row": None,
                       "max_missed_fraction": None, "temperature_limit": None, "check_gain_condition": False}})
    with tempfile.TemporaryDirectory(prefix="adaptarm-replay-") as folder:
        outcome = run(cfg, SimBackend(setup, engine=cfg.engine), folder, setup=setup, paced=False, skip=basis.skips)
        if outcome.status == "interrupted":
            raise KeyboardInterrupt  # Ctrl-C stops the command, not just this replay
        if outcome.status != "completed":
            raise ParameterError("LOG", f"its replay on the sim backend stopped ({outcome.status}: {outcome.trip})")
        info, table = read_log_table(folder)
    res = result_from_table(table.to_pandas(), info, controller=controller)
    res.meta.update({"scenario": basis.scenario.name, "replay": mode, "reference": basis.reference_kind,
                     "skipped_cycles": outcome.timing["skipped"]})
    return res
