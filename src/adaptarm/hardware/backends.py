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

    def skipped(self, cycles: int) -> None:
        """The periods the runner skipped pass for the plant too, under the duty last written, and for
        its sensor (which samples every period: a velocity by difference spans one period, not the gap)."""
        n, h, p = self.n_joints, self.h, self._params
        for _ in range(cycles if self.k > 0 else 0):
            self._advance()
            _q, _dq, self.sensor_state = self._fn.measure(p.measure, self.sensor_state, self.z[:n], self.z[n:2 * n], h)

    def read(self) -> Reading:
        if not self.is_open:
            raise BackendError("sim backend read while closed")
        n, h, p = self.n_joints, self.h, self._params
        if self.k > 0:
            self._advance()
        else:
            self.k = 1
        q_m, dq_m, self.sensor_state = self._fn.measure(p.measure, self.sensor_state, self.z[:n], self.z[n:2 * n], h)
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
