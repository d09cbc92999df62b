"""The real-time runner: a fixed-rate loop from backend readings to PWM commands, supervised and logged.

Each cycle ``k`` (scheduled at ``t0 + k h`` on an absolute clock, so lateness never accumulates):
if the loop wakes after cycle ``k + 1``'s deadline too, the cycles whose deadlines have passed are
skipped (counted as missed, and by the supervisor's missed-in-a-row rule) and the loop runs the
latest one, so the reference and the log's time stay on the wall clock (the plant's) rather than
falling behind it; the law still advances one period per cycle it runs.  Then: read the backend, check the
reading, evaluate the (soft-started) reference, run the controller and
the scenario's actuator chain (effectiveness injection, torque-to-PWM, saturation, rate limiter:
the objects the simulator uses, or their compiled step), check the command, write it, log the
sample, advance the controller.  On a supervisor trip the zero PWM goes out in the same cycle; on a
trip, an exception, Ctrl-C or SIGTERM the backend is stopped (zero PWM on every joint, torque off)
and closed, and the log is closed with the outcome.  A log that cannot be written (a full disk) stops
the run the same way, with the status ``log_failed``.

Memory: the cycle-timing statistics are kept as running counts and histograms (:class:`CycleStats`),
not per cycle, so a run holds the same memory however long it lasts: the log's buffer of
``log_chunk`` samples, refused where it does not fit.
"""

from __future__ import annotations

import gc
import math
import signal
import threading
import time
import warnings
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
from ..simulation.binding import first_call
from ..trajectories.trajectories import soft_start_reference
from .backends import Backend, BackendError, SimBackend, WatchdogExpired
from .config import HwConfig
from .emulator import LATE
from .log import LogWriteError, RunLog, columns
from .supervisor import Supervisor, Trip


class EmulatorLateWarning(UserWarning):
    """Against adaptarm's bus emulator, ``max_missed_in_row`` was reached and, as
    ``supervisor.missed_on_emulator = "warn"`` asks, the run went on (an arm would have tripped)."""


class StopRequested(Exception):
    """SIGINT or SIGTERM asked the run to stop (raised by the loop between cycles, handled by the runner)."""


@dataclass
class RunOutcome:
    """How a run ended.

    Attributes
    ----------
    status : ``"completed"``; ``"completed_late"`` (completed, but more than the supervisor's
        ``max_missed_fraction`` of its deadlines were missed: the log has that many late or skipped
        cycles); ``"tripped"``; ``"interrupted"``; ``"error"``; ``"stop_failed"``; ``"log_failed"``
        (the log could not be written, e.g. a full disk: the arm was stopped, ``log_error`` says why)
    trip : the supervisor's trip, if any
    samples : the samples logged
    timing : compute and jitter percentiles, ``missed``, ``skipped`` and ``missed_fraction``
    folder : the log folder (None: no log)
    stop_errors : what the stop or close could not do
    log_error : what could not be written to the log folder, if anything
    log_incomplete : ``run.json`` could not be written at the end either (it still says ``running``)
    """

    status: str
    trip: Trip | None
    samples: int
    timing: dict[str, float]
    folder: Path | None
    stop_errors: list[str] = field(default_factory=list)  # what the stop or close could not do
    log_error: str | None = None
    log_incomplete: bool = False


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
    n_t = max(2, int(run_duration * 200) + 1)  # 200 points a second, from 0 to the end
    lo_q, hi_q = np.full(n, np.inf), np.full(n, -np.inf)
    for start in range(0, n_t, 100_000):  # in blocks: memory bounded however long the run
        t_block = np.arange(start, min(start + 100_000, n_t)) * (run_duration / (n_t - 1))
        block = setup.trajectory.evaluate_many(t_block)[0]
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


def _sampling_half(cfg: HwConfig, setup: Any) -> tuple[Any, Any, Any, str]:
    """The loop's sampling half (:func:`~adaptarm.simulation.sampled_loop.sample_period`: law,
    effectiveness, chain, update), compiled unless ``engine = "python"`` or a component has no kernel:
    ``((functions, components), parameters, schedule, engine)``, ``functions`` the loop module or the
    Python engine's namespace."""
    from ..simulation.binding import LoopComponents, loop_functions
    from ..simulation.loop_data import Schedule

    parts = LoopComponents(setup.model, setup.controller, setup.trajectory, setup.effectiveness)
    fn, params, engine = loop_functions(parts, cfg.engine)
    return (fn, parts), params, Schedule.of_period(setup.options.period, 1, setup.controller.n_delta), engine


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
    (functions, parts), params, schedule, engine = _sampling_half(cfg, setup)
    sample_period = functions.sample_period
    info = {"config": cfg.model_dump(mode="json"), "backend": backend.describe(), "period": h,
            "engine": engine, "paced": paced, "duration": run_duration}
    if out is not None:
        check_log_memory(cfg.log_chunk, len(columns(n, ctrl.n_state, ctrl.n_delta, tuple(act.output_names),
                                                    tuple(act.stage_names))))
    try:
        log = (RunLog(out, info, n, ctrl.n_state, ctrl.n_delta, cfg.log_chunk, tuple(act.output_names),
                      tuple(act.stage_names)) if out is not None else None)
    except OSError as exc:
        raise ParameterError("--out", f"cannot write the log to {out}: {exc.strerror or exc}") from None
    stats = CycleStats()  # the cycles run: compute time, jitter, late ones (the others were skipped or not reached)
    status, k, n_skipped = "completed", 0, 0
    x, a_state = ctrl.init(), act.init()
    output_names, flag_names = tuple(act.output_names), tuple(act.stage_names)
    zero = np.zeros(n)
    stop_errors: list[str] = []
    with _signals_as_flag() as requested, _collector_paused():
        try:
            _warm_up(functions, parts, params, schedule, ctrl, act, traj, n)  # compile or load it before the arm is taken
            if requested:
                raise StopRequested(requested[0])
            backend.open()
            if backend.emulator_report() is not None:  # adaptarm's emulator: its lateness is this machine's
                sup.on_missed = cfg.supervisor.missed_on_emulator
                sup.late_cause = lambda: emulator_cause(backend.emulator_report())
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
                jitter_k = max(0.0, woke - scheduled) if paced else 0.0
                reading = backend.read()
                started = clock()  # compute time: supervisor, reference, law, chain, log (not the I/O)
                if q_start is None:
                    q_start = np.array(reading.q, dtype=float)
                trip = sup.check_reading(t, reading, driving=bool(np.any(duty != 0.0)))
                if trip is None:
                    qd, dqd, ddqd = soft_start_reference(traj, t, q_start, cfg.soft_start)
                    sample = sample_period(params, schedule, t, x, a_state, reading.q, reading.dq, qd, dqd, ddqd)
                    duty, a_state = sample.held, sample.a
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
                    log.append({"t": t, "compute_us": 1e6 * (before_write - started), "jitter_us": 1e6 * jitter_k,
                                "missed": float(late), "supervisor_ok": 1.0,
                                "q": reading.q, "dq": reading.dq,
                                "qd": qd, "dqd": dqd, "tau": sample.tau, "duty": duty, "delta": sample.delta,
                                "current": reading.current, "temperature": reading.temperature,
                                "pwm_measured": reading.pwm, "x": x, "bound_hits": sample.hits,
                                **dict(zip(output_names, sample.outputs, strict=True)),
                                **dict(zip(flag_names, sample.flags, strict=True))})
                done = clock()
                stats.add((before_write - started) + (done - after_write), jitter_k, late,
                          io=(started - woke) + (after_write - before_write))
                x = sample.x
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
        except LogWriteError as exc:  # a full disk: stop the arm, say what the folder holds
            status = "log_failed"
            sup.external(max(k, 0) * h, "log", str(exc))
        except BackendError as exc:
            status = "tripped"
            detail = str(exc)
            report = _final_report(backend)  # against the emulator: how late it was itself
            if report is not None:
                detail += f"; the bus is adaptarm's emulator: {_emulator_note(report, isinstance(exc, WatchdogExpired))}"
            sup.external(max(k, 0) * h, "communication", detail)
        except Exception as exc:
            status = "error"
            sup.external(max(k, 0) * h, "exception", f"{type(exc).__name__}: {exc}")
            raise
        finally:
            emulator = _final_report(backend)  # before the stop: it asks the emulator
            # zero PWM on every joint, torque off, close: on every path, each step tried whatever the
            # previous one did, and what failed is reported (signals only set the flag meanwhile)
            for what, fn in (("stop", backend.stop), ("close", backend.close)):
                try:
                    fn()
                except Exception as exc:  # noqa: BLE001 - keep going: the log must still be closed
                    stop_errors.append(f"{what}: {type(exc).__name__}: {exc}")
            stop_errors += list(getattr(backend, "stop_failures", []) or [])
            if log is not None:
                log.finish()  # the last chunk and the stream's end (a write error is kept, not raised)
                if log.error is not None and status not in ("log_failed", "error"):
                    status = "log_failed"
                    sup.external(max(k, 0) * h, "log", log.error)
            timing = stats.timing(n_skipped)
            if emulator is not None:
                timing["emulator"] = {**emulator, "missed_in_row_waived": dict(sup.waived)}
            late_limit = cfg.supervisor.max_missed_fraction
            if status == "completed" and late_limit is not None and timing["missed_fraction"] > late_limit:
                status = "completed_late"  # ran to the end, but not at its rate: a script must be able to tell
            if stop_errors and status in ("completed", "completed_late", "interrupted"):
                status = "stop_failed"
            timing["lateness"] = lateness(timing, info["backend"], h)
            outcome = {"status": status, "trip": sup.trip.to_dict() if sup.trip else None, "timing": timing,
                       "max_missed_fraction": late_limit, "stop_errors": stop_errors}
            if log is not None:
                log.close(outcome)  # never raises an OSError: log.error, log.info_error say what failed
                status = log.info["status"]  # log_failed where the file's close failed too
    waived = sup.waived
    if waived["times"]:
        warnings.warn(EmulatorLateWarning(
            f"{cfg.supervisor.max_missed_in_row} or more deadlines were missed in a row "
            f"{'once' if waived['times'] == 1 else str(waived['times']) + ' times'} (first at "
            f"t = {waived['first_time']:.3f} s, at most {waived['most_in_row']} in a row): {waived['why'] or 'cause unknown'}. "
            "Not tripped: the bus is adaptarm's emulator (supervisor.missed_on_emulator = \"warn\"); an arm trips here"),
            stacklevel=2)
    return RunOutcome(status, sup.trip, log.total if log is not None else k, timing, out, stop_errors,
                      log_error=log.error if log is not None else None,
                      log_incomplete=log is not None and log.info_error is not None)


def _warm_up(functions: Any, parts: Any, params: Any, schedule: Any, ctrl: Any, act: Any, traj: Any, n: int) -> None:
    """One throw-away sample of the law and the chain, compiled (or loaded) first, interruptibly."""
    z = np.zeros(n)
    qd, dqd, ddqd = traj.evaluate(0.0)
    args = (params, schedule, 0.0, np.asarray(ctrl.init(), float), np.asarray(act.init(), float), z, z, qd, dqd, ddqd)
    first_call(functions, "sample_period", parts, *args)
    functions.sample_period(*args)


class CycleStats:
    """The cycle-timing statistics of a run in constant memory: the cycles run and run late, and
    histograms of compute time and jitter with :data:`BINS_PER_DECADE` logarithmic bins per decade
    from 1 ns to 1000 s (a percentile is its bin's geometric middle: within 0.6 %; 0 is its own bin)."""

    BINS_PER_DECADE = 200
    LOWEST = 1e-9  # [s]
    DECADES = 12

    def __init__(self) -> None:
        n_bins = self.DECADES * self.BINS_PER_DECADE + 2  # 0 (and below 1 ns), the decades, above 1000 s
        self.compute = [0] * n_bins
        self.jitter = [0] * n_bins
        self.io = [0] * n_bins
        self.ran = 0
        self.late = 0
        # what made each late cycle late: the largest of its wake-up delay, its bus I/O and its compute
        self.late_by = {"wake-up": 0, "bus I/O": 0, "compute": 0}

    def _bin(self, seconds: float) -> int:
        if not seconds >= self.LOWEST:  # 0, NaN
            return 0
        if seconds >= self.LOWEST * 10.0**self.DECADES:
            return len(self.compute) - 1
        return int(math.log10(seconds / self.LOWEST) * self.BINS_PER_DECADE) + 1

    def add(self, compute: float, jitter: float, late: bool, io: float = 0.0) -> None:
        """One cycle run: its compute time, jitter (how late it woke) and bus I/O time (the read and the
        write) [s], and whether its command went out late."""
        self.compute[self._bin(compute)] += 1
        self.jitter[self._bin(jitter)] += 1
        self.io[self._bin(io)] += 1
        self.ran += 1
        self.late += bool(late)
        if late:
            parts = {"wake-up": jitter, "bus I/O": io, "compute": compute}
            self.late_by[max(parts, key=lambda k: parts[k])] += 1

    def percentile(self, which: str, q: float) -> float:
        """The ``q`` percentile [s] of ``"compute"`` or ``"jitter"`` over the cycles run (0 if none)."""
        hist = getattr(self, which)
        if self.ran == 0:
            return 0.0
        rank = round(q / 100.0 * (self.ran - 1))  # the sample's index in sorted order
        seen = 0
        i = 0
        for i, count in enumerate(hist):  # noqa: B007 - the bin where the loop stops is the answer
            seen += count
            if seen > rank:
                break
        if i == 0:
            return 0.0
        return self.LOWEST * 10.0 ** ((i - 0.5) / self.BINS_PER_DECADE)

    def timing(self, n_skipped: int) -> dict[str, float]:
        """Percentiles over the cycles run; missed deadlines = the cycles run late + the cycles skipped,
        out of the cycles run or skipped."""
        n_missed = self.late + n_skipped
        return {"compute_median_us": 1e6 * self.percentile("compute", 50),
                "compute_p99_us": 1e6 * self.percentile("compute", 99),
                "jitter_p99_us": 1e6 * self.percentile("jitter", 99),
                "io_median_us": 1e6 * self.percentile("io", 50), "io_p99_us": 1e6 * self.percentile("io", 99),
                "late_by": dict(self.late_by),
                "missed": n_missed, "skipped": n_skipped, "missed_fraction": n_missed / max(self.ran + n_skipped, 1)}


def _final_report(backend: Backend) -> dict[str, Any] | None:
    """The emulator's lateness report at the run's end (None on an arm); a failed read says so."""
    try:
        return backend.emulator_report()
    except Exception as exc:  # noqa: BLE001 - the stop must follow whatever this does
        return {"late": None, "worst_ms": None, "load": None, "error": f"{type(exc).__name__}: {exc}"}


def _late_times(report: dict[str, Any]) -> str:
    """How often, and by how much at worst, the emulator counted itself late (``report["late"]`` not None)."""
    late = report["late"]
    worst = f", by up to {report.get('worst_ms') or 0.0:.3g} ms" if late else ""
    return f"more than {1e3 * LATE:g} ms late {'once' if late == 1 else f'{late} times'}{worst}"


def emulator_cause(report: dict[str, Any] | None) -> str | None:
    """Whose lateness it was, against adaptarm's emulator (``report``: :meth:`Backend.emulator_report`):
    the emulator's (it counted itself late) or the controller's process (the emulator kept up), both on
    this machine, with its load; None on an arm."""
    if report is None:
        return None
    load = report.get("load")
    busy = f"machine busy: load {load:.2f}" if load is not None else "machine busy"
    late = report.get("late")
    if late is None:
        return f"the emulator did not report its own lateness ({busy})"
    if late > 0:
        return f"the emulator fell behind ({busy}): it ran {_late_times(report)}"
    return f"the controller's process ran late ({busy}); the emulator kept up"


def _emulator_note(report: dict[str, Any], silence: bool) -> str:
    """A communication error against the emulator: the machine's load and how late the emulator itself
    was.  ``silence`` (a watchdog expiry: the controller was silent for longer than the watchdog): both
    processes run on this machine, so it is this machine's lateness, not the arm's."""
    load = report.get("load")
    loaded = f"load {load:.2f}" if load is not None else "load unknown"
    late = report.get("late")
    if late is None:
        itself = "the emulator did not report its own lateness"
    else:
        itself = f"the emulator itself ran {_late_times(report)}"
    if silence:
        return f"this machine's lateness (machine busy: {loaded}), not the arm's; {itself}"
    return f"on this machine ({loaded}): {itself}"


def lateness(timing: dict[str, Any], backend: dict[str, Any], period: float) -> str | None:
    """Why a run's cycles were late, in a sentence, and whose lateness it was: the arm's bus, the
    controller's computer, or (the port is a pseudo-terminal, or the arm simulated) an emulator on
    this machine that could not keep up; None when no cycle was late.  Against adaptarm's emulator
    (``timing["emulator"]``: its report) it says whether the emulator counted itself late."""
    late_by = timing.get("late_by") or {}
    n_late = sum(late_by.values())
    if not n_late and not timing.get("skipped"):
        return None
    cause = max(late_by, key=lambda k: late_by[k]) if n_late else "wake-up"
    share = f"{late_by.get(cause, 0)} of {n_late} late cycles" if n_late else f"{timing.get('skipped', 0)} skipped cycles"
    ms = 1e3 * period
    own = emulator_cause(timing.get("emulator"))
    if cause == "bus I/O":
        where = (f"mostly waiting on the bus ({share}; read + write p99 {timing.get('io_p99_us', 0.0) / 1e3:.3g} ms "
                 f"of a {ms:.3g} ms period)")
        if own is not None:
            whose = f"{own}; the bus is adaptarm's emulator, on this machine: it is not the arm's lateness"
        elif backend.get("emulated"):
            whose = (f"the port {backend.get('port')} is {backend.get('emulated')}: the emulator, which runs on this "
                     "machine, answered late (a busy machine; it is not the arm's lateness)")
        else:
            whose = "the arm's bus answered late (baud rate, the USB adapter's latency timer, cabling)"
    elif cause == "compute":
        where = (f"mostly in the controller's own computation ({share}; compute p99 "
                 f"{timing.get('compute_p99_us', 0.0) / 1e3:.3g} ms of a {ms:.3g} ms period)")
        whose = "this computer was too slow or too busy for the rate (engine = \"auto\" compiles the law)"
    else:
        where = (f"mostly waking late ({share}; wake-up jitter p99 {timing.get('jitter_p99_us', 0.0) / 1e3:.3g} ms "
                 f"of a {ms:.3g} ms period)")
        whose = "the operating system ran the controller late (a busy machine)"
    if own is not None and cause != "bus I/O":
        whose += f"; against adaptarm's emulator: {own}"
    return f"{where}: {whose}"


def check_log_memory(chunk: int, n_columns: int) -> None:
    """Refuse a ``log_chunk`` whose buffer cannot fit in the available memory: the buffer of ``chunk``
    samples of ``n_columns`` float64 columns, twice while a chunk is written (the rest of a run's
    memory does not grow with its duration or rate)."""
    from ..simulation.simulator import available_memory

    need = 2 * 8 * chunk * n_columns
    free = available_memory()
    if free is not None and need > 0.5 * free:
        fit = max(1, int(0.25 * free / (8 * n_columns)))
        raise ParameterError("log_chunk", f"{chunk:,} samples of {n_columns} columns need about {need / 1024**3:.2g} GiB "
                                          f"while a chunk is written, and {free / 1024**3:.2g} GiB are available: at "
                                          f"most {fit:,} fit (the default 250 is plenty)")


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
    """Sleep until ``deadline``, without spinning: a process that spins through the end of each period
    is always runnable, and on a busy machine the scheduler makes it wait its turn, for up to tens of
    ms (a woken sleeper runs at once); the sleep's overshoot is tens of microseconds."""
    while True:
        left = deadline - clock()
        if left <= 0:
            return
        sleep(left)


def make_backend(name: str, cfg: HwConfig, setup: Any, port: str | None = None) -> Backend:
    if name == "sim":
        return SimBackend(setup, engine=cfg.engine, record=False)  # no history of its writes: memory stays flat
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
