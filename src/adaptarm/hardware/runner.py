"""The real-time runner: a fixed-rate loop from backend readings to PWM commands, supervised and logged.

Each cycle ``k`` (scheduled at ``t0 + k h`` on an absolute clock, so lateness never accumulates):
if the loop wakes after cycle ``k + 1``'s deadline too, the cycles whose deadlines have passed are
skipped (counted as missed, and by the supervisor's missed-in-a-row rule) and the loop runs the
latest one, so the reference and the log's time stay on the wall clock (the plant's) rather than
falling behind it; the law still advances one period per cycle it runs.  Then: read the backend, check the reading, evaluate the (soft-started) reference, run the controller and
the scenario's actuator chain (effectiveness injection, torque-to-PWM, saturation, rate limiter:
the objects the simulator uses, or their compiled step), check the command, write it, log the
sample, advance the controller.  On a supervisor trip the zero PWM goes out in the same cycle; on a
trip, an exception, Ctrl-C or SIGTERM the backend is stopped (zero PWM on every joint, torque off)
and closed, and the log is closed with the outcome.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..actuators.chain import PWMActuation
from ..errors import ParameterError
from ..laws.controllers import AdaptiveController
from ..scenarios import get_scenario
from ..trajectories.trajectories import soft_start_reference
from .backends import Backend, BackendError, SimBackend
from .config import HwConfig
from .log import RunLog
from .supervisor import Supervisor, Trip


class StopRequested(Exception):
    """SIGINT or SIGTERM asked the run to stop (raised by the loop between cycles, handled by the runner)."""


@dataclass
class RunOutcome:
    """How a run ended.

    Attributes
    ----------
    status : ``"completed"``; ``"completed_late"`` (completed, but more than the supervisor's
        ``max_missed_fraction`` of its deadlines were missed: the log has that many late or skipped
        cycles); ``"tripped"``; ``"interrupted"``; ``"error"``; ``"stop_failed"``
    trip : the supervisor's trip, if any
    samples : the samples logged
    timing : compute and jitter percentiles, ``missed``, ``skipped`` and ``missed_fraction``
    folder : the log folder (None: no log)
    stop_errors : what the stop or close could not do
    """

    status: str
    trip: Trip | None
    samples: int
    timing: dict[str, float]
    folder: Path | None
    stop_errors: list[str] = field(default_factory=list)  # what the stop or close could not do


def build_setup(cfg: HwConfig) -> Any:
    scenario = get_scenario(cfg.scenario)
    try:
        scenario.check_controller(cfg.controller)
    except ParameterError as exc:
        raise ParameterError("controller", exc.message) from None
    setup = scenario.build(scenario.settings(cfg.settings), cfg.controller)
    if not isinstance(setup.effectiveness, PWMActuation):
        raise ParameterError("settings.fidelity", "a hardware run drives the arm in PWM: the scenario must build the PWM "
                                                  "actuator chain (QArm scenarios with fidelity motor, sensing or limits)")
    return setup


def preflight(cfg: HwConfig, setup: Any, duration: float | None = None) -> list[str]:
    """Checks before anything moves: the trajectory inside the limits (minus margin), the supervisor's
    joints matching the arm, and (optionally) the gain condition (3.37).  Returns what passed;
    raises ParameterError naming what fails."""
    n = setup.model.n_joints
    sup = Supervisor(cfg.supervisor, n)
    run_duration = float(duration or cfg.duration)
    t_all = np.linspace(0.0, run_duration, max(2, int(run_duration * 200) + 1))
    lo_q, hi_q = np.full(n, np.inf), np.full(n, -np.inf)
    for start in range(0, t_all.shape[0], 100_000):  # in blocks: memory bounded however long the run
        block = setup.trajectory.evaluate_many(t_all[start:start + 100_000])[0]
        lo_q, hi_q = np.minimum(lo_q, block.min(axis=0)), np.maximum(hi_q, block.max(axis=0))
    for j in range(n):
        lo, hi = float(lo_q[j]), float(hi_q[j])
        if lo < sup.lower[j] or hi > sup.upper[j]:
            raise ParameterError("trajectory", f"joint {j + 1} reaches [{np.degrees(lo):.1f}, {np.degrees(hi):.1f}] deg, "
                                               f"outside the limits minus margin [{np.degrees(sup.lower[j]):.1f}, "
                                               f"{np.degrees(sup.upper[j]):.1f}] deg")
    q0 = np.asarray(setup.q0, float)
    if np.any(q0 < sup.lower) or np.any(q0 > sup.upper):
        raise ParameterError("q0", "the start pose is outside the limits minus margin")
    passed = [f"trajectory within the limits over {cfg.duration:g} s", "start pose within the limits"]
    ctrl = setup.controller
    if cfg.supervisor.check_gain_condition and isinstance(ctrl, AdaptiveController):
        if ctrl.gain_margin <= 0:
            raise ParameterError("kr", f"gain condition (3.37) violated (margin {ctrl.gain_margin:.4g}); set "
                                       "supervisor.check_gain_condition = false to run anyway")
        passed.append(f"gain condition (3.37) holds (margin {ctrl.gain_margin:.4g})")
    return passed


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Short garbage-collector pauses inside the real-time loop: what exists is frozen (cheap), so that
    a collection during the run walks only the objects the run creates, not the whole process (a
    long-lived process, a test-suite's or a notebook's, otherwise pauses for tens of ms)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextmanager
def _signals_as_flag():  # type: ignore[no-untyped-def]
    """While the run lasts (its stop included), SIGINT and SIGTERM append their name to the yielded
    list instead of raising; the loop checks it between cycles."""
    requested: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield requested
        return

    def handler(signum: int, frame: Any) -> None:
        requested.append(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield requested
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)


def _controller_step(cfg: HwConfig, setup: Any) -> Any:
    """The compiled controller + chain step when the engine allows it, else None (the objects)."""
    if cfg.engine == "python":
        return None
    from ..simulation.binding import LoopComponents, why_not_compiled

    parts = LoopComponents(setup.model, setup.controller, setup.trajectory, setup.effectiveness)
    if why_not_compiled(parts) is not None:
        return None
    from ..simulation.compiled import controller_step_function

    return controller_step_function(setup.controller, setup.effectiveness)


def run(cfg: HwConfig, backend: Backend, out: str | Path | None, *, setup: Any = None, paced: bool = True,
        duration: float | None = None, clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], Any] = time.sleep, skip: Mapping[int, int] | None = None) -> RunOutcome:
    """Run ``cfg`` on ``backend`` (opened and stopped here); log into ``out`` (None: no log).

    Ctrl-C and SIGTERM only set a flag, checked once per cycle: they never interrupt a transfer on the
    bus (which could leave the SDK's port unusable for the stop) nor the stop itself.

    Parameters
    ----------
    cfg : the run's configuration.
    backend : the arm.
    out : the log folder, or None.
    setup : the scenario's objects (default: built from ``cfg``).
    paced : follow ``clock`` (the wall clock); False: run the cycles one after another.
    duration : seconds (default ``cfg.duration``).
    clock, sleep : the monotonic clock [s] and the sleep the pacing uses (a test drives them).
    skip : unpaced runs only: ``{k: m}`` skips the ``m`` cycles from cycle ``k`` on, as a paced run does
        when it wakes ``m`` deadlines late (the backend is told, the log has the gap, they count as
        missed): the skipped cycles of a log, replayed (:func:`adaptarm.logs.replay.replay`).
    """
    setup = setup or build_setup(cfg)
    run_duration = float(duration or cfg.duration)
    skips = _check_skips(skip, paced)
    preflight(cfg, setup, run_duration)
    ctrl, act, traj = setup.controller, setup.effectiveness, setup.trajectory
    n = setup.model.n_joints
    h = setup.options.period
    n_cycles = int(round(run_duration / h)) + 1
    sup = Supervisor(cfg.supervisor, n, h)
    step = _controller_step(cfg, setup)
    info = {"config": cfg.model_dump(mode="json"), "backend": backend.describe(), "period": h,
            "engine": "compiled" if step is not None else "python", "paced": paced, "duration": run_duration}
    try:
        log = RunLog(out, info, n, ctrl.n_state, ctrl.n_delta, cfg.log_chunk) if out is not None else None
    except OSError as exc:
        raise ParameterError("--out", f"cannot write the log to {out}: {exc.strerror or exc}") from None
    compute = np.zeros(n_cycles)
    jitter = np.zeros(n_cycles)
    missed = np.zeros(n_cycles, dtype=bool)  # a cycle run late (its command after the next deadline)
    ran = np.zeros(n_cycles, dtype=bool)  # the cycles run (the others were skipped or not reached)
    status, k, n_skipped = "completed", 0, 0
    x, a_state = ctrl.init(), act.init()
    zero = np.zeros(n)
    stop_errors: list[str] = []
    with _signals_as_flag() as requested, _collector_paused():
        try:
            _warm_up(step, ctrl, act, traj, n, h)  # compile or load the step before the arm is taken
            if requested:
                raise StopRequested(requested[0])
            backend.open()
            duty = zero
            t0 = clock()
            q_start = None
            k = -1
            while k + 1 < n_cycles:
                if requested:
                    raise StopRequested(requested[0])
                k += 1
                skipped = 0
                if paced and k == 0:
                    t0 = clock()  # the schedule starts with the first reading
                elif paced:
                    _sleep_until(t0 + k * h, clock, sleep)
                    skipped = int((clock() - t0) / h) - k  # deadlines passed since cycle k's
                elif k in skips:
                    skipped = skips[k]
                if skipped >= 1:  # cycle k + 1's deadline has passed too: skip to the latest one
                    skipped = min(skipped, n_cycles - 1 - k)
                    k += skipped
                    n_skipped += skipped
                    backend.skipped(skipped)
                else:
                    skipped = 0
                t = k * h
                scheduled = t0 + t
                woke = clock()
                jitter[k] = max(0.0, woke - scheduled) if paced else 0.0
                reading = backend.read()
                started = clock()  # compute time: supervisor, reference, law, chain, log (not the I/O)
                if q_start is None:
                    q_start = np.array(reading.q, dtype=float)
                trip = sup.check_reading(t, reading, driving=bool(np.any(duty != 0.0)))
                if trip is None:
                    qd, dqd, ddqd = soft_start_reference(traj, t, q_start, cfg.soft_start)
                    if step is not None:
                        tau, x_next, hits, duty, a_state, outputs, flags = step(
                            x, reading.q, reading.dq, qd, dqd, ddqd, h, t, a_state)
                    else:
                        tau, dx = ctrl.evaluate(x, t, reading.q, reading.dq, qd, dqd, ddqd)
                        duty, a_state, outputs, flags = act.sample_stages(a_state, t, tau, h)
                        x_next, hits = ctrl.advance(x, dx, h)
                    trip = sup.check_command(t, duty)
                if trip is not None:
                    backend.write(zero)  # the same cycle
                    status = "tripped"
                    if log is not None:  # the reading that tripped it, with the zero that went out
                        log.append({"t": t, "supervisor_ok": 0.0, "q": reading.q, "dq": reading.dq, "duty": zero,
                                    "current": reading.current, "temperature": reading.temperature,
                                    "pwm_measured": reading.pwm, "x": x})
                    break
                before_write = clock()
                backend.write(duty)
                after_write = clock()
                late = paced and after_write > scheduled + h  # the command went out after the next deadline
                if log is not None:
                    log.append({"t": t, "compute_us": 1e6 * (before_write - started), "jitter_us": 1e6 * jitter[k],
                                "missed": float(late), "supervisor_ok": 1.0,
                                "q": reading.q, "dq": reading.dq,
                                "qd": qd, "dqd": dqd, "tau": tau, "lambda_tau": outputs[0], "duty_command": outputs[1],
                                "duty_saturated": outputs[2], "duty": duty, "saturation": flags[0],
                                "rate_limit": flags[1], "delta": act.effectiveness.delta(t), "current": reading.current,
                                "temperature": reading.temperature, "pwm_measured": reading.pwm, "x": x,
                                "bound_hits": hits})
                done = clock()
                compute[k] = (before_write - started) + (done - after_write)
                missed[k], ran[k] = late, True
                x = x_next
                trip = sup.check_timing(t, bool(late), skipped=skipped)
                if trip is not None:
                    backend.write(zero)
                    status = "tripped"
                    break
        except StopRequested as exc:
            status = "interrupted"
            sup.external(max(k, 0) * h, "interrupted", f"{exc} received")
        except KeyboardInterrupt:  # raised by code rather than delivered to our handler
            status = "interrupted"
            sup.external(max(k, 0) * h, "interrupted", "KeyboardInterrupt")
        except BackendError as exc:
            status = "tripped"
            sup.external(max(k, 0) * h, "communication", str(exc))
        except Exception as exc:
            status = "error"
            sup.external(max(k, 0) * h, "exception", f"{type(exc).__name__}: {exc}")
            raise
        finally:
            # zero PWM on every joint, torque off, close: on every path, each step tried whatever the
            # previous one did, and what failed is reported (signals only set the flag meanwhile)
            for what, fn in (("stop", backend.stop), ("close", backend.close)):
                try:
                    fn()
                except Exception as exc:  # noqa: BLE001 - keep going: the log must still be closed
                    stop_errors.append(f"{what}: {type(exc).__name__}: {exc}")
            stop_errors += list(getattr(backend, "stop_failures", []) or [])
            timing = _timing(compute, jitter, missed, ran, n_skipped)
            late_limit = cfg.supervisor.max_missed_fraction
            if status == "completed" and late_limit is not None and timing["missed_fraction"] > late_limit:
                status = "completed_late"  # ran to the end, but not at its rate: a script must be able to tell
            if stop_errors and status in ("completed", "completed_late", "interrupted"):
                status = "stop_failed"
            outcome = {"status": status, "trip": sup.trip.to_dict() if sup.trip else None, "timing": timing,
                       "max_missed_fraction": late_limit, "stop_errors": stop_errors}
            if log is not None:
                log.close(outcome)
    return RunOutcome(status, sup.trip, log.total if log is not None else k, timing, out, stop_errors)


def _warm_up(step: Any, ctrl: Any, act: Any, traj: Any, n: int, h: float) -> None:
    """One throw-away evaluation of the law and the chain (numba loads or compiles on first call)."""
    z = np.zeros(n)
    qd, dqd, ddqd = traj.evaluate(0.0)
    if step is not None:
        step(ctrl.init(), z, z, qd, dqd, ddqd, h, 0.0, act.init())
    else:
        tau, dx = ctrl.evaluate(ctrl.init(), 0.0, z, z, qd, dqd, ddqd)
        act.sample_stages(act.init(), 0.0, tau, h)
        ctrl.advance(ctrl.init(), dx, h)


def _timing(compute: np.ndarray, jitter: np.ndarray, late: np.ndarray, ran: np.ndarray,
            n_skipped: int) -> dict[str, float]:
    """Percentiles over the cycles run; missed deadlines = the cycles run late + the cycles skipped,
    out of the cycles run or skipped."""
    n_ran = int(ran.sum())
    n_missed = int(late.sum()) + n_skipped
    if n_ran == 0:  # a trip or a stop before the first command: zeros, not NaN
        ran = np.zeros_like(ran)
        ran[0] = True
    return {"compute_median_us": float(1e6 * np.median(compute[ran])),
            "compute_p99_us": float(1e6 * np.percentile(compute[ran], 99)),
            "jitter_p99_us": float(1e6 * np.percentile(jitter[ran], 99)),
            "missed": n_missed, "skipped": n_skipped, "missed_fraction": n_missed / max(n_ran + n_skipped, 1)}


def _check_skips(skip: Mapping[int, int] | None, paced: bool) -> dict[int, int]:
    """``skip`` as a dict of whole numbers >= 1 (cycles from 1 on), for an unpaced run only."""
    if not skip:
        return {}
    if paced:
        raise ParameterError("skip", "is for an unpaced run (a paced one skips the cycles whose deadlines passed)")
    out: dict[int, int] = {}
    for k, m in skip.items():
        if any(isinstance(v, bool) or not isinstance(v, int | np.integer) for v in (k, m)) or k < 1 or m < 1:
            raise ParameterError("skip", f"maps a cycle >= 1 to a number of cycles >= 1, got {k!r}: {m!r}")
        out[int(k)] = int(m)
    return out


def _sleep_until(deadline: float, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], Any] = time.sleep) -> None:
    """Sleep most of the way, then spin the last fraction of a millisecond (sleep overshoots)."""
    while True:
        left = deadline - clock()
        if left <= 0:
            return
        if left > 0.0015:
            sleep(left - 0.001)


def make_backend(name: str, cfg: HwConfig, setup: Any, port: str | None = None) -> Backend:
    if name == "sim":
        return SimBackend(setup, engine=cfg.engine)
    if name == "dynamixel":
        from .dynamixel import DynamixelBackend

        if len(cfg.dynamixel.ids) != setup.model.n_joints:
            raise ParameterError("dynamixel.ids", f"needs one entry per joint ({setup.model.n_joints})")
        return DynamixelBackend(cfg.dynamixel, cfg.supervisor.pwm_cap, port, period=setup.options.period)
    if name == "qarm":
        from .quanser import QArmBackend

        if setup.model.n_joints != 2:
            raise ParameterError("scenario", "the qarm backend drives the shoulder and elbow: a 2-joint QArm scenario")
        return QArmBackend(identifier=port or cfg.qarm.identifier, board=cfg.qarm.board,
                           watchdog_ms=cfg.qarm.watchdog_ms, period=setup.options.period)
    raise ParameterError("--backend", f"must be sim, qarm or dynamixel, got {name!r}")
