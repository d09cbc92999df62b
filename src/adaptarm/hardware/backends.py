"""Backends: a joint-space arm driven in PWM (voltage) mode, behind one protocol.

A backend is opened, read once per cycle (:class:`Reading`), written once per cycle (the signed PWM
duty of each joint, -1..1), stopped (zero PWM on every joint, torque off) and closed; it is a context
manager whose exit always stops and closes it.  :class:`SimBackend` is the simulated arm: the plant,
sensor, motor and joint limits of a scenario, integrated by the simulator's own loop functions
(:mod:`adaptarm.simulation.sampled_loop`), so a run against it reproduces the offline simulation.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..actuators.chain import PWMActuation


class BackendError(RuntimeError):
    """The arm did not answer, answered wrongly, or reported a fault (the message says which)."""


class WatchdogExpired(BackendError):
    """The arm stopped driving by itself: its watchdog heard no command for longer than its time."""


@dataclass
class Reading:
    """One sample of the arm: angles [rad], speeds [rad/s], currents [A], the PWM the servos apply,
    temperatures [C], hardware-error bits per joint (0: none) and the read's wall time [s]."""

    q: FloatArray
    dq: FloatArray
    current: FloatArray
    pwm: FloatArray
    temperature: FloatArray
    error_bits: FloatArray
    stamp: float = field(default_factory=time.perf_counter)


_MULTI_PERIOD: dict[int, tuple[Any, Any]] = {}  # id of a loop module -> (the module, its multi-period advance)


def _compile_multi_period(fn: Any) -> Any:
    """A compiled function that runs ``len(held)`` periods of ``fn``'s integrating half and sensor, the
    ``i``-th under ``held[i]``, without the GIL: ``(params, schedule, t, h, z, held, work, sensor_state)
    -> (q_m, dq_m, sensor_state)`` after the last, ``z`` advanced in place."""
    import numba

    integrate, measure = fn.integrate_period, fn.measure

    @numba.njit(nogil=True)
    def advance(params, schedule, t, h, z, held, work, sensor_state):  # type: ignore[no-untyped-def]
        n = held.shape[1]
        q_m, dq_m = z[:n].copy(), z[n:2 * n].copy()
        for i in range(held.shape[0]):
            integrate(params, schedule, t + i * h, z, held[i], work)
            q_m, dq_m, sensor_state = measure(params.measure, sensor_state, z[:n], z[n:2 * n], h)
        return q_m, dq_m, sensor_state

    return advance


class Backend(ABC):
    """Protocol of a PWM-mode arm.  ``stop`` must be safe to call at any time, more than once."""

    name: str = "backend"
    n_joints: int

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self) -> Reading: ...

    @abstractmethod
    def write(self, duty: FloatArray) -> None:
        """Command the signed PWM duty (-1..1) of each joint."""

    @abstractmethod
    def stop(self) -> None:
        """Zero PWM on every joint, then torque off."""

    @abstractmethod
    def close(self) -> None: ...

    def skipped(self, cycles: int) -> None:  # noqa: B027 - a no-op by default: a real arm moves on by itself
        """The runner skipped ``cycles`` cycles (it woke too late): an arm in the real world moved on
        meanwhile by itself; a simulated one must be told (:class:`SimBackend`)."""

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name}

    def emulator_report(self) -> dict[str, Any] | None:
        """On adaptarm's bus emulator (once open): its own lateness since the open (``late``: how many
        times, ``worst_ms``) and the machine's load (``load``); None on an arm (the default)."""
        return None

    def __enter__(self) -> Backend:
        try:
            self.open()
        except BaseException:  # __exit__ does not run when __enter__ raises: stop what open() started
            try:
                self.stop()
            finally:
                self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            self.close()


class SimBackend(Backend):
    """The simulated arm of a scenario's setup (plant, sensor, motor of its PWM chain, joint limits).

    Each :meth:`read` after the first advances the plant by one period ``h`` with the duty last
    written (RK4 sub-steps and joint stops as in the simulator), then measures it; so a loop that
    reads, computes and writes once per period reproduces the simulator's sampled-data run.  The
    wall clock plays no part: pacing is the runner's, and the cycles it skips pass for the plant
    too (:meth:`skipped`).  ``record`` keeps what was written in ``writes`` (tests).
    """

    name = "sim"

    def __init__(self, setup: Any, *, substeps: int | None = None, engine: str = "auto", record: bool = True) -> None:
        from ..simulation.binding import LoopComponents, loop_functions
        from ..simulation.loop_data import Schedule

        act = setup.effectiveness
        if not isinstance(act, PWMActuation):
            raise TypeError("the sim backend needs a PWM actuation chain")
        self.setup = setup
        self.act = act
        self.n_joints = setup.model.n_joints
        self.h = setup.options.period
        self.substeps = int(substeps or setup.options.substeps)
        parts = LoopComponents(setup.model, setup.controller, setup.trajectory, act, setup.sensor, setup.limits)
        self._parts = parts
        # the loop's own integrating half, sensor and joint limits: compiled when every component allows it
        self._fn, self._params, self.engine = loop_functions(parts, engine)
        self._schedule = Schedule.of_period(self.h, self.substeps, setup.controller.n_delta)
        self.is_open = False
        self.torque_on = False
        self.record = record
        self.writes: list[FloatArray] = []
        self.stops = 0

    def open(self) -> None:
        n = self.n_joints
        q0, dq0 = np.asarray(self.setup.q0, float), np.asarray(self.setup.dq0, float)
        self.z = np.concatenate((q0, dq0, self._parts.drive_states(q0, dq0)))  # (q, dq, drivetrain states)
        self._work = np.empty((5, self.z.shape[0]))  # the integrator's stages
        self.sensor_state = self.setup.sensor.init(self.z[:n]) if self.setup.sensor is not None else np.zeros(0)
        self.held = np.zeros(n)
        self.k = 0
        self.is_open = True
        self.torque_on = True
        # one throw-away call of each loop function, so loading compiled code never stalls a cycle
        from ..simulation.binding import first_call

        p = self._params
        period = (p, self._schedule, 0.0, self.z.copy(), self.held, self._work)
        first_call(self._fn, "integrate_period", self._parts, *period)
        self._fn.integrate_period(*period)
        sensed = (p.measure, self.sensor_state.copy(), self.z[:n].copy(), self.z[n:2 * n].copy(), self.h)
        first_call(self._fn, "measure", self._parts, *sensed)
        self._fn.measure(*sensed)

    def _advance(self) -> None:
        """One period of the plant with the held duty: the loop's integrating half (RK4 sub-steps, then
        the joint stops after each)."""
        self._fn.integrate_period(self._params, self._schedule, (self.k - 1) * self.h, self.z, self.held, self._work)
        self.k += 1

    def _sense(self) -> tuple[FloatArray, FloatArray]:
        """The sensor's sample of the present state, ``(q_m, dq_m)``; its state moves on."""
        n = self.n_joints
        q_m, dq_m, self.sensor_state = self._fn.measure(self._params.measure, self.sensor_state, self.z[:n],
                                                        self.z[n:2 * n], self.h)
        return q_m, dq_m

    def skipped(self, cycles: int) -> None:
        """The periods the runner skipped pass for the plant too, under the duty last written, and for
        its sensor (which samples every period: a velocity by difference spans one period, not the gap)."""
        for _ in range(cycles if self.k > 0 else 0):
            self._advance()
            self._sense()

    def read(self) -> Reading:
        if not self.is_open:
            raise BackendError("sim backend read while closed")
        if self.k > 0:
            self._advance()
        else:
            self.k = 1
        return self._reading(*self._sense())

    def advance_many(self, duties: FloatArray) -> Reading | None:
        """What ``write(duties[i]); read()`` does for each row ``i`` in turn, in one call: ``len(duties)``
        periods of the plant, the ``i``-th under ``duties[i]`` (zero while the torque is off), the sensor
        sampled after each; the reading after the last (None for no rows).  After the first read only.

        On the compiled engine the periods run in one compiled call that releases the GIL, so that a
        thread beside it (the bus emulator's) answers meanwhile; the result is the same, bit for bit, as
        the Python loop, which the Python engine runs.
        """
        if not self.is_open or self.k < 1:
            raise BackendError("sim backend advanced while closed or before its first read")
        rows = np.array(duties, dtype=float).reshape(-1, self.n_joints)
        if not self.torque_on:
            rows[:] = 0.0
        if rows.shape[0] == 0:
            return None
        h = self.h
        advance = self._multi_period()
        if advance is None:  # the Python engine: the loop itself
            for row in rows:
                self.held = row.copy()
                self._advance()
                q_m, dq_m = self._sense()
        else:
            q_m, dq_m, self.sensor_state = advance(self._params, self._schedule, (self.k - 1) * h, h, self.z, rows,
                                                   self._work, self.sensor_state)
            self.k += rows.shape[0]
            self.held = rows[-1].copy()
        if self.record:
            self.writes.extend(row.copy() for row in rows)
        return self._reading(q_m, dq_m)

    def _multi_period(self) -> Any:
        """The compiled multi-period advance for this backend's loop functions (compiled on first use,
        once per process and loop module: it calls them, so it is not cached on disk, where it would
        outlive a change of theirs), or None on the Python engine."""
        if self.engine != "compiled":
            return None
        key = id(self._fn)
        if key not in _MULTI_PERIOD:
            _MULTI_PERIOD[key] = (self._fn, _compile_multi_period(self._fn))  # the module kept: its id stays its own
        return _MULTI_PERIOD[key][1]

    def prepare_advance(self) -> None:
        """Compile :meth:`advance_many` now (on copies: the plant does not move), so that its first call
        in a real-time thread does not stall."""
        advance = self._multi_period()
        if advance is None or not self.is_open:
            return
        args = (self._params, self._schedule, 0.0, self.h, self.z.copy(), np.zeros((1, self.n_joints)),
                self._work.copy(), self.sensor_state.copy())
        if advance.signatures:  # compiled already in this process
            advance(*args)
            return
        import logging

        log = logging.getLogger("adaptarm.compile")  # the CLI prints its INFO lines on stderr
        log.info("compiling the plant's multi-period advance (once per process: it calls the loop's own code) ...")
        started = time.perf_counter()
        advance(*args)
        log.info("compiled the plant's multi-period advance in %.1f s", time.perf_counter() - started)

    def _reading(self, q_m: FloatArray, dq_m: FloatArray) -> Reading:
        """The reading of the present state, from the sensor's ``q_m`` and ``dq_m``."""
        n = self.n_joints
        motor = self.act.motor
        servos = np.asarray(motor.servos, float)
        speed = self.act.motor_speed(self.z) if hasattr(self.act, "motor_speed") else self.z[n:2 * n]
        current = servos * motor.current(self.held, speed)  # the joint's servos together
        temperature = 30.0 if motor.temperature is None else motor.temperature
        return Reading(q=np.asarray(q_m, float), dq=np.asarray(dq_m, float), current=current, pwm=self.held.copy(),
                       temperature=np.full(n, temperature), error_bits=np.zeros(n))

    def write(self, duty: FloatArray) -> None:
        if not self.is_open:
            raise BackendError("sim backend written while closed")
        self.held = np.array(duty, dtype=float) if self.torque_on else np.zeros(self.n_joints)
        if self.record:
            self.writes.append(self.held.copy())

    def stop(self) -> None:
        if self.is_open:
            self.held = np.zeros(self.n_joints)
            self.writes.append(self.held.copy())
        self.torque_on = False
        self.stops += 1

    def close(self) -> None:
        self.is_open = False

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "substeps": self.substeps, "period": self.h, "engine": self.engine,
                "emulated": "a simulated arm"}
