"""Plant-side layers of a sampled-data run: sensing and joint limits.

Both are loop components (see :mod:`adaptarm.simulation.sampled_loop`): a sensor provides
``measure_kernel(params, state, q, dq, h) -> (q_m, dq_m, state_next)``, joint limits provide
``limits_kernel(params, z) -> (z, on_stop)``; their methods only call these kernels, which read their
parameters by name (:class:`SensorParameters`, :class:`JointLimitParameters`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel, with_into_form
from .._validation import FloatArray, as_positive_scalar, as_vector, check_bounds


class SensorParameters(NamedTuple):
    """:class:`Sensor` as its kernels read it: the angle's quantisation ``step`` [rad] (0: exact),
    ``difference`` (1.0: velocity by backward difference of the quantised angle, 0.0: the speed
    channel), the difference's low-pass ``cutoff_hz`` and the speed channel's ``speed_step`` [rad/s]
    (0: exact)."""

    step: float
    difference: float
    cutoff_hz: float
    speed_step: float


class JointLimitParameters(NamedTuple):
    """:class:`JointLimits`: the stops per joint [rad]."""

    lower: FloatArray
    upper: FloatArray


@kernel
def quantise(q: FloatArray, step: float) -> FloatArray:
    """Round to the encoder resolution ``step`` (no rounding when ``step == 0``)."""
    if step == 0.0:
        return q.copy()
    return np.round(q / step) * step


@kernel
def joint_stops_into(z: FloatArray, lower: FloatArray, upper: FloatArray, on: FloatArray) -> None:
    """Clamp q to ``[lower, upper]`` and drop the outward velocity, in place in ``z = (q, dq)``; ``on``: 1
    per joint on a stop."""
    n = lower.shape[0]
    for i in range(n):
        on[i] = 0.0
        if z[i] <= lower[i]:
            z[i] = lower[i]
            z[n + i] = max(z[n + i], 0.0)
            on[i] = 1.0
        elif z[i] >= upper[i]:
            z[i] = upper[i]
            z[n + i] = min(z[n + i], 0.0)
            on[i] = 1.0


@kernel
def joint_stops(z: FloatArray, lower: FloatArray, upper: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`joint_stops_into` on a copy of ``z``: ``(z limited, on)``."""
    out = z.copy()
    on = np.empty(lower.shape[0])
    joint_stops_into(out, lower, upper, on)
    return out, on


@kernel
def exact_measure_into(params, state: FloatArray, q: FloatArray, dq: FloatArray, h: float, q_m: FloatArray,
                       dq_m: FloatArray) -> FloatArray:
    """Exact sensing into ``q_m``, ``dq_m``: the plant state itself; returns the (empty) state."""
    for i in range(q.shape[0]):
        q_m[i] = q[i]
        dq_m[i] = dq[i]
    return state


@with_into_form(exact_measure_into)
@kernel
def exact_measure(params, state: FloatArray, q: FloatArray, dq: FloatArray, h: float):
    """Exact sensing (the default): the controller reads the plant state itself."""
    q_m, dq_m = np.empty(q.shape[0]), np.empty(q.shape[0])
    state = exact_measure_into(params, state, q, dq, h, q_m, dq_m)
    return q_m, dq_m, state


@kernel
def encoder_velocity(params: SensorParameters, state: FloatArray, q_m: FloatArray, dq: FloatArray, h: float):
    """The velocity channel of :class:`Sensor` for the quantised angle ``q_m``: ``(dq_m, next state)``.

    ``params`` a :class:`SensorParameters`; state = previous quantised angle and filtered velocity.
    ``params.difference`` 0: the speed channel, rounded to ``params.speed_step`` (0: exact); 1: backward
    difference of the quantised angle through a first-order low-pass of ``params.cutoff_hz``."""
    n = q_m.shape[0]
    out = np.empty(2 * n)
    out[:n] = q_m
    if params.difference == 0.0:
        out[n:] = quantise(dq, params.speed_step)
    else:
        alpha = np.exp(-2.0 * np.pi * params.cutoff_hz * h)
        out[n:] = alpha * state[n:] + (1.0 - alpha) * (q_m - state[:n]) / h
    return out[n:].copy(), out


@kernel
def encoder_measure(params: SensorParameters, state: FloatArray, q: FloatArray, dq: FloatArray, h: float):
    """:class:`Sensor`: the angle quantised to ``params.step``, then :func:`encoder_velocity`."""
    q_m = quantise(q, params.step)
    dq_m, out = encoder_velocity(params, state, q_m, dq, h)
    return q_m, dq_m, out


@kernel
def free_joints_into(params, z: FloatArray, on: FloatArray) -> None:
    """No joint limits, in place: ``z`` unchanged, no joint on a stop."""
    for i in range(on.shape[0]):
        on[i] = 0.0


@with_into_form(free_joints_into)
@kernel
def free_joints(params, z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """No joint limits (the default): the state unchanged, no joint on a stop."""
    on = np.empty(z.shape[0] // 2)
    free_joints_into(params, z, on)
    return z, on


@kernel
def limit_joints_into(params: JointLimitParameters, z: FloatArray, on: FloatArray) -> None:
    """:class:`JointLimits` in place: the stops ``params.lower``, ``params.upper``."""
    joint_stops_into(z, params.lower, params.upper, on)


@with_into_form(limit_joints_into)
@kernel
def limit_joints(params: JointLimitParameters, z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:class:`JointLimits`: the stops ``params.lower``, ``params.upper``."""
    return joint_stops(z, params.lower, params.upper)


DYNAMIXEL_SPEED_UNIT = 0.229 * 2.0 * np.pi / 60.0  # [rad/s]: one unit of a Dynamixel's Present Velocity


@dataclass(frozen=True)
class Sensor:
    """What the controller measures.

    ``counts_per_rev``: encoder quantisation of the angle (QArm: 4096, 12-bit absolute), ``None`` = exact.
    ``velocity``: ``"speed"`` (the servo's speed channel) or ``"difference"`` (backward difference of
    the quantised angle through a first-order low-pass of ``cutoff_hz``).
    ``speed_unit``: the speed channel's resolution [rad/s], to which it is rounded; ``None`` = exact.
    A Dynamixel servo reports its Present Velocity as a whole number of 0.229 rpm
    (:data:`DYNAMIXEL_SPEED_UNIT`, XM540-W270 / XM430 e-manual, address 128).
    """

    counts_per_rev: int | None = 4096
    velocity: Literal["speed", "difference"] = "speed"
    cutoff_hz: float = 50.0
    speed_unit: float | None = None

    def __post_init__(self) -> None:
        from ..errors import ParameterError

        cpr = self.counts_per_rev
        if cpr is not None and (isinstance(cpr, bool) or not isinstance(cpr, (int, np.integer)) or cpr < 2):
            raise ParameterError("counts_per_rev", f"must be a whole number >= 2 (or None: exact), got {cpr!r}")
        if self.velocity not in ("speed", "difference"):
            from ..errors import ParameterError

            raise ParameterError("velocity", f"must be 'speed' or 'difference', got {self.velocity!r}")
        as_positive_scalar("cutoff_hz", self.cutoff_hz)
        if self.speed_unit is not None:
            as_positive_scalar("speed_unit", self.speed_unit)
            if self.velocity != "speed":
                raise ParameterError("speed_unit", "rounds the servo's speed channel: it needs velocity='speed' "
                                                   "(velocity='difference' differences the angle instead)")

    measure_kernel = staticmethod(encoder_measure)

    def init(self, q0: FloatArray) -> FloatArray:
        """State: previous quantised angle and filtered velocity."""
        return np.concatenate((self.quantise(q0), np.zeros_like(q0)))

    def kernel_parameters(self) -> SensorParameters:
        return SensorParameters(step=float(self.step), difference=1.0 if self.velocity == "difference" else 0.0,
                                cutoff_hz=float(self.cutoff_hz),
                                speed_step=0.0 if self.speed_unit is None else float(self.speed_unit))

    @property
    def step(self) -> float:
        return 0.0 if self.counts_per_rev is None else 2.0 * np.pi / self.counts_per_rev

    def quantise(self, q: FloatArray) -> FloatArray:
        return quantise(q, self.step)

    def measure(self, state: FloatArray, q: FloatArray, dq: FloatArray, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(measured q, measured dq, next state): :meth:`quantise`, then the velocity channel (the
        compiled engine runs :func:`encoder_measure`, the same two steps)."""
        q_m = self.quantise(q)
        dq_m, out = encoder_velocity(self.kernel_parameters(), state, q_m, dq, float(h))
        return q_m, dq_m, out

    def describe(self) -> dict[str, Any]:
        return {"counts_per_rev": self.counts_per_rev, "velocity": self.velocity, "cutoff_hz": self.cutoff_hz,
                "speed_unit": self.speed_unit}


class JointLimits:
    """Mechanical stops: an angle that reaches its range stays there and loses its outward velocity."""

    def __init__(self, lower: ArrayLike, upper: ArrayLike) -> None:
        self.lower = as_vector("lower", lower)
        self.upper = as_vector("upper", upper, self.lower.shape[0])
        check_bounds("lower", self.lower, "upper", self.upper, floor=None)

    limits_kernel = staticmethod(limit_joints)

    def kernel_parameters(self) -> JointLimitParameters:
        return JointLimitParameters(lower=np.ascontiguousarray(self.lower, dtype=np.float64),
                                    upper=np.ascontiguousarray(self.upper, dtype=np.float64))

    def apply(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(state with stops enforced, 1 per joint that is on a stop)."""
        return self.limits_kernel(self.kernel_parameters(), z)

    def describe(self) -> dict[str, Any]:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist()}
