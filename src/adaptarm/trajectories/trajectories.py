"""Desired trajectories: ``evaluate(t) -> (qd, dqd, ddqd)``.

:class:`SmoothSine` is the family used by the thesis (4.1) and chapter 5::

    qd_i(t) = offset_i + a_i sin(w_i t) (1 - exp(-c_i t^3))

The factor ``1 - exp(-c t^3)`` starts the motion with zero velocity and acceleration.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel, with_into_form
from .._validation import FloatArray, as_positive_scalar, as_vector
from ..errors import ParameterError

Reference = tuple[FloatArray, FloatArray, FloatArray]


class SmoothSineParameters(NamedTuple):
    """:class:`SmoothSine` per joint: ``offset + amplitude sin(omega t) (1 - exp(-c t^3))``."""

    amplitude: FloatArray
    omega: FloatArray
    c: FloatArray
    offset: FloatArray


class SampledTrajectoryParameters(NamedTuple):
    """:class:`SampledTrajectory`: the table's first instant ``t0`` and step ``h`` [s], and its rows."""

    t0: float
    h: float
    qd: FloatArray
    dqd: FloatArray
    ddqd: FloatArray


def _array(value: Any) -> FloatArray:
    return np.ascontiguousarray(value, dtype=np.float64)


@kernel
def smooth_sine_kernel(
    t: float, amplitude: FloatArray, omega: FloatArray, c: FloatArray, offset: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position, velocity and acceleration of the smooth-start sine (pure, numba-compatible)."""
    s = np.sin(omega * t)
    co = np.cos(omega * t)
    ex = np.exp(-c * t**3)
    g = 1.0 - ex
    dg = 3.0 * c * t**2 * ex
    ddg = (6.0 * c * t - 9.0 * c * c * t**4) * ex
    q = offset + amplitude * s * g
    dq = amplitude * (omega * co * g + s * dg)
    ddq = amplitude * (-omega * omega * s * g + 2.0 * omega * co * dg + s * ddg)
    return q, dq, ddq


@kernel
def smooth_sine(params: SmoothSineParameters, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:class:`SmoothSine` as a trajectory kernel; ``params`` a :class:`SmoothSineParameters`."""
    return smooth_sine_kernel(t, params.amplitude, params.omega, params.c, params.offset)


@kernel
def smooth_sine_into(params: SmoothSineParameters, t: float, qd: FloatArray, dqd: FloatArray, ddqd: FloatArray) -> None:
    """:func:`smooth_sine` written into ``qd``, ``dqd``, ``ddqd``: the same :func:`smooth_sine_kernel`,
    called joint by joint with floats, so that compiled code evaluates it without temporary arrays."""
    for i in range(qd.shape[0]):
        qd[i], dqd[i], ddqd[i] = smooth_sine_kernel(t, params.amplitude[i], params.omega[i], params.c[i], params.offset[i])


with_into_form(smooth_sine_into)(smooth_sine)


class Trajectory(ABC):
    """A desired joint trajectory.

    A kind with a compiled kernel sets ``trajectory_kernel(params, t) -> (qd, dqd, ddqd)`` (module
    level, ``@kernel``) and :meth:`kernel_parameters` (a :class:`typing.NamedTuple` its kernel reads by
    name, or a plain tuple; floats as Python floats, arrays float64 C-contiguous); ``evaluate`` then
    only calls it, and the compiled engine calls the same function.  A kind without one overrides
    :meth:`evaluate`.
    """

    n_joints: int
    trajectory_kernel: Any = None

    def kernel_parameters(self) -> Any:
        """The values ``trajectory_kernel`` takes."""
        raise NotImplementedError(f"{type(self).__name__} has no kernel parameters")

    def evaluate(self, t: float) -> Reference:
        if self.trajectory_kernel is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither trajectory_kernel nor evaluate()")
        return self.trajectory_kernel(self.kernel_parameters(), float(t))

    def evaluate_many(self, t: ArrayLike) -> Reference:
        """``evaluate`` on a grid: arrays of shape ``(len(t), n)``."""
        refs = [self.evaluate(float(tk)) for tk in np.asarray(t, dtype=float)]
        return tuple(np.array([ref[i] for ref in refs]).reshape(len(refs), self.n_joints) for i in range(3))  # type: ignore[return-value]

    @abstractmethod
    def describe(self) -> dict[str, Any]: ...


class SmoothSine(Trajectory):
    """``offset + amplitude sin(omega t) (1 - exp(-c t^3))`` per joint.

    Examples
    --------
    >>> traj = thesis_ch4_trajectory()
    >>> [v.tolist() for v in traj.evaluate(0.0)]
    [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    """

    def __init__(self, amplitude: ArrayLike, omega: ArrayLike, c: ArrayLike, offset: ArrayLike = 0.0) -> None:
        self.amplitude = as_vector("amplitude", amplitude)
        n = self.amplitude.shape[0]
        self.omega = as_vector("omega", omega, n)
        if np.any(self.omega <= 0):  # omega = 0 is a constant zero reference, not a sine (and c > 0 below)
            raise ParameterError("omega", f"entries must be > 0 [rad/s], got {self.omega.tolist()}")
        self.c = as_vector("c", c, n)
        self.offset = as_vector("offset", offset, n)
        if np.any(self.c <= 0):
            raise ParameterError("c", f"entries must be > 0, got {self.c.tolist()}")
        self.n_joints = n

    trajectory_kernel = staticmethod(smooth_sine)

    def kernel_parameters(self) -> SmoothSineParameters:
        return SmoothSineParameters(amplitude=_array(self.amplitude), omega=_array(self.omega), c=_array(self.c),
                                    offset=_array(self.offset))

    def evaluate_many(self, t: ArrayLike) -> Reference:
        # the kernel broadcasts: a column of times gives one row per time
        return self.trajectory_kernel(self.kernel_parameters(), np.asarray(t, dtype=float)[:, None])

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "smooth-sine", "amplitude": self.amplitude.tolist(), "omega": self.omega.tolist(),
            "c": self.c.tolist(), "offset": self.offset.tolist(),
        }


def thesis_ch4_trajectory() -> SmoothSine:
    """Trajectory (4.1): ``[0.7, 1.2] sin(t) (1 - exp(-0.3 t^3))`` rad."""
    return SmoothSine(amplitude=[0.7, 1.2], omega=1.0, c=0.3)


class CallableTrajectory(Trajectory):
    """A user-supplied trajectory.

    ``position(t)`` is required; ``velocity`` and ``acceleration`` should be given exactly.  Where they
    are omitted they are computed by central differences with step ``h`` (error O(h^2)).
    """

    def __init__(
        self,
        position: Callable[[float], ArrayLike],
        velocity: Callable[[float], ArrayLike] | None = None,
        acceleration: Callable[[float], ArrayLike] | None = None,
        *,
        h: float = 1e-4,
    ) -> None:
        for name, fn in (("position", position), ("velocity", velocity), ("acceleration", acceleration)):
            if fn is not None and not callable(fn):
                raise ParameterError(name, "must be callable as f(t) -> array")
        self._p, self._v, self._a, self._h = position, velocity, acceleration, as_positive_scalar("h", h)
        self.n_joints = as_vector("position(0)", position(0.0)).shape[0]

    def _vec(self, name: str, value: ArrayLike) -> FloatArray:
        return as_vector(name, value, self.n_joints)

    def evaluate(self, t: float) -> Reference:
        h = self._h
        q = self._vec("position(t)", self._p(t))
        if self._v is not None:
            dq = self._vec("velocity(t)", self._v(t))
        else:
            dq = (self._vec("position", self._p(t + h)) - self._vec("position", self._p(t - h))) / (2 * h)
        if self._a is not None:
            ddq = self._vec("acceleration(t)", self._a(t))
        elif self._v is not None:
            ddq = (self._vec("velocity", self._v(t + h)) - self._vec("velocity", self._v(t - h))) / (2 * h)
        else:
            ddq = (self._vec("position", self._p(t + h)) - 2 * q + self._vec("position", self._p(t - h))) / (h * h)
        return q, dq, ddq

    def describe(self) -> dict[str, Any]:
        return {"kind": "callable", "position": getattr(self._p, "__name__", repr(self._p))}


def soft_start_reference(traj: Trajectory, t: float, q_start: FloatArray, ramp: float) -> Reference:
    """``q_start + s (qd - q_start)`` with ``s`` a quintic smoothstep over ``ramp`` seconds (C2 at both
    ends): how a hardware run moves from the measured pose onto ``traj``."""
    qd, dqd, ddqd = traj.evaluate(t)
    if ramp <= 0 or t >= ramp:
        return qd, dqd, ddqd
    u = t / ramp
    s, ds, dds = (10 * u**3 - 15 * u**4 + 6 * u**5, (30 * u**2 - 60 * u**3 + 30 * u**4) / ramp,
                  (60 * u - 180 * u**2 + 120 * u**3) / ramp**2)
    gap = qd - q_start
    return q_start + s * gap, s * dqd + ds * gap, s * ddqd + 2 * ds * dqd + dds * gap


class SoftStart(Trajectory):
    """``traj`` entered from ``q_start`` over ``ramp`` seconds (:func:`soft_start_reference`), as a
    hardware run does; a replay of its log uses it (Python engine: it wraps another trajectory)."""

    def __init__(self, traj: Trajectory, q_start: ArrayLike, ramp: float) -> None:
        self.traj = traj
        self.n_joints = traj.n_joints
        self.q_start = as_vector("q_start", q_start, traj.n_joints)
        if isinstance(ramp, bool) or not np.isfinite(ramp) or ramp < 0:
            raise ParameterError("ramp", f"must be a finite number of seconds >= 0, got {ramp!r}")
        self.ramp = float(ramp)

    def evaluate(self, t: float) -> Reference:
        return soft_start_reference(self.traj, float(t), self.q_start, self.ramp)

    def describe(self) -> dict[str, Any]:
        return {"kind": "soft-start", "ramp": self.ramp, "q_start": self.q_start.tolist(), "then": self.traj.describe()}


@kernel
def sampled_reference(params: SampledTrajectoryParameters, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:class:`SampledTrajectory`: linear interpolation in a table; ``params`` a
    :class:`SampledTrajectoryParameters`.  At a table's own instant (to 1e-9 of a step) it returns that
    row exactly; beyond the ends, the end rows."""
    qd, dqd, ddqd = params.qd, params.dqd, params.ddqd
    last = qd.shape[0] - 1
    u = (t - params.t0) / params.h
    k = np.floor(u + 0.5)
    if abs(u - k) < 1e-9:
        i = int(min(max(k, 0.0), last))
        return qd[i].copy(), dqd[i].copy(), ddqd[i].copy()
    i = int(min(max(np.floor(u), 0.0), last - 1))
    w = min(max(u - i, 0.0), 1.0)
    return ((1.0 - w) * qd[i] + w * qd[i + 1], (1.0 - w) * dqd[i] + w * dqd[i + 1],
            (1.0 - w) * ddqd[i] + w * ddqd[i + 1])


class SampledTrajectory(Trajectory):
    """A reference given as a table on an even time grid (a log's ``qd``, ``dqd``): linear
    interpolation between rows, the rows themselves at their instants.  ``ddqd`` defaults to the
    gradient of ``dqd`` (second order inside, first at the ends).  Compiled (:func:`sampled_reference`)."""

    def __init__(self, t: ArrayLike, qd: ArrayLike, dqd: ArrayLike, ddqd: ArrayLike | None = None) -> None:
        t_arr = np.asarray(t, dtype=float)
        if t_arr.ndim != 1 or t_arr.shape[0] < 2 or not np.all(np.isfinite(t_arr)):
            raise ParameterError("t", "must be a finite vector of at least 2 instants")
        h = float(np.median(np.diff(t_arr)))
        if not (h > 0 and np.all(np.abs(np.diff(t_arr) - h) <= 1e-6 * h)):
            raise ParameterError("t", "must be evenly spaced (resample the table first)")
        self.qd = np.ascontiguousarray(np.asarray(qd, dtype=float))
        if self.qd.ndim != 2 or self.qd.shape[0] != t_arr.shape[0]:
            raise ParameterError("qd", f"must be ({t_arr.shape[0]}, n), got {self.qd.shape}")
        self.n_joints = int(self.qd.shape[1])
        self.dqd = np.ascontiguousarray(np.asarray(dqd, dtype=float))
        if self.dqd.shape != self.qd.shape:
            raise ParameterError("dqd", f"must have the shape of qd {self.qd.shape}, got {self.dqd.shape}")
        self.ddqd = (np.gradient(self.dqd, t_arr, axis=0) if ddqd is None else np.asarray(ddqd, dtype=float))
        self.ddqd = np.ascontiguousarray(self.ddqd)
        if self.ddqd.shape != self.qd.shape:
            raise ParameterError("ddqd", f"must have the shape of qd {self.qd.shape}, got {self.ddqd.shape}")
        for name in ("qd", "dqd", "ddqd"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ParameterError(name, "has non-finite entries")
        self.t0, self.h = float(t_arr[0]), h

    trajectory_kernel = staticmethod(sampled_reference)

    def kernel_parameters(self) -> SampledTrajectoryParameters:
        return SampledTrajectoryParameters(t0=float(self.t0), h=float(self.h), qd=_array(self.qd), dqd=_array(self.dqd),
                                           ddqd=_array(self.ddqd))

    def describe(self) -> dict[str, Any]:
        return {"kind": "sampled", "t0": self.t0, "h": self.h, "samples": int(self.qd.shape[0])}
