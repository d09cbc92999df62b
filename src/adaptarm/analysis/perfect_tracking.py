"""The torque that perfect tracking needs: inverse dynamics of the desired trajectory.

If the arm followed ``qd(t)`` exactly, the actuators would have to deliver

    tau*(t) = M(qd) ddqd + C(qd, dqd) dqd + G(qd) + F(dqd)

(the *true* plant model, friction and rotor inertia included), and with an effectiveness
``Lambda = I + delta`` the controller would have to command ``tau*(t) / (1 + delta(t))``.  Their
squared integrals over ``[0, T]`` are the torque rows of Tables 4.1 and 5.1-5.5 for a perfectly
tracking controller: the physical scale of those rows for a run that tracks well.  (They are not a
strict lower bound for a run that does not track: a controller that lags the trajectory may use
less torque; our chapter 4 runs come within a few tens of per cent of them.)

For a PWM chain the commanded figure is that of the effectiveness alone: the chain's back-EMF (an
extra speed-proportional loss), its torque-to-PWM scale and its saturation are not included.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import cumulative_simpson, simpson

from .._validation import FloatArray, as_positive_scalar
from ..actuators.chain import Actuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError
from ..models.base import KernelModel, inverse_dynamics_kernel
from ..trajectories.trajectories import Trajectory


class PerfectTrackingTorque(NamedTuple):
    """Torque of perfect tracking on a time grid: ``applied`` and ``commanded``, each ``(N, n)`` [N m]."""

    t: FloatArray
    applied: FloatArray
    commanded: FloatArray


class TorqueIntegrals(NamedTuple):
    """Per joint ``int_0^T tau_i^2 dt`` [N^2 m^2 s] of the applied and the commanded torque."""

    t_final: float
    applied: FloatArray
    commanded: FloatArray


def _effectiveness(effectiveness: Effectiveness | Actuation) -> Effectiveness:
    """The effectiveness of an actuation chain, or the effectiveness itself."""
    return effectiveness.effectiveness if isinstance(effectiveness, Actuation) else effectiveness


def perfect_tracking_torque(
    model: KernelModel, trajectory: Trajectory, effectiveness: Effectiveness | Actuation, t: ArrayLike
) -> PerfectTrackingTorque:
    """Applied and commanded torque of perfect tracking at the times ``t``.

    Parameters
    ----------
    model : KernelModel
        The true plant model (the one the simulator integrates, not the controller's nominal one).
    trajectory : Trajectory
        The desired trajectory; ``evaluate_many`` gives ``qd, dqd, ddqd`` on the grid.
    effectiveness : Effectiveness or Actuation
        The true effectiveness ``delta(t)`` (an actuation chain contributes its effectiveness).
    t : array_like, shape (N,)
        Times [s].

    Returns
    -------
    PerfectTrackingTorque
        ``applied = M(qd) ddqd + C(qd, dqd) dqd + G(qd) + F(dqd)`` and
        ``commanded = applied / (1 + delta(t))``, each of shape ``(N, n)``.

    Examples
    --------
    >>> from adaptarm import ConstantEffectiveness, thesis_ch4_trajectory, two_link_imi
    >>> pt = perfect_tracking_torque(two_link_imi(), thesis_ch4_trajectory(),
    ...                              ConstantEffectiveness([-0.75, -0.75]), [0.0, 1.0])
    >>> bool(np.allclose(pt.commanded, 4.0 * pt.applied))
    True
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise ParameterError("t", f"must be a 1-D array of times, got shape {t.shape}")
    qd, dqd, ddqd = (np.asarray(v, dtype=float).reshape(t.size, model.n_joints) for v in trajectory.evaluate_many(t))
    kernels, theta = model.kernels, model.theta
    # the kernels are scalar (numba's nopython subset), so they are applied point by point
    applied = np.array([inverse_dynamics_kernel(kernels, theta, a, b, c) for a, b, c in zip(qd, dqd, ddqd, strict=True)])
    applied = applied.reshape(t.size, model.n_joints)
    delta = _effectiveness(effectiveness).delta_many(t)
    return PerfectTrackingTorque(t=t, applied=applied, commanded=applied / (1.0 + delta))


def _grid(t_final: float, effectiveness: Effectiveness, rate_hz: float) -> list[FloatArray]:
    """Pieces of a fine grid over [0, t_final], split where delta jumps (each piece is smooth)."""
    edges = [0.0] + sorted(b for b in effectiveness.breakpoints if 0.0 < b < t_final) + [t_final]
    pieces = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        # an odd number of points (even number of intervals) suits Simpson's rule
        n_int = max(2, 2 * int(np.ceil(0.5 * (hi - lo) * rate_hz)))
        piece = np.linspace(lo, hi, n_int + 1)
        # evaluate delta at the left limit of a jump, so a piece never sees the next value
        piece[-1] = np.nextafter(hi, lo) if hi < t_final else hi
        pieces.append(piece)
    return pieces


def _pieces(
    model: KernelModel, trajectory: Trajectory, effectiveness: Effectiveness | Actuation, t_final: float, rate_hz: float,
) -> Any:
    """Validate the horizon and grid, then yield ``(piece, perfect-tracking torque on it)`` per smooth piece."""
    t_final = as_positive_scalar("t_final", t_final)
    rate_hz = as_positive_scalar("rate_hz", rate_hz)
    eff = _effectiveness(effectiveness)
    for piece in _grid(t_final, eff, rate_hz):
        yield piece, perfect_tracking_torque(model, trajectory, eff, piece)


def perfect_tracking_cumulative(
    model: KernelModel, trajectory: Trajectory, effectiveness: Effectiveness | Actuation, t_final: float,
    *, rate_hz: float = 1000.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Running integrals ``int_0^t tau_i^2 ds`` of perfect tracking on a fine grid.

    Parameters
    ----------
    model, trajectory, effectiveness
        As in :func:`perfect_tracking_torque`.
    t_final : float
        Horizon T [s] (> 0).
    rate_hz : float
        Grid density [points per second]; the integrand is smooth (except where delta jumps, where
        the grid is split), so Simpson's rule on 1 kHz is accurate to far below the printed digits.

    Returns
    -------
    t : (N,) grid [s]
    applied, commanded : (N, n) running integrals [N^2 m^2 s] (``scipy.integrate.cumulative_simpson``).
    """
    ts, apps, cmds = [], [], []
    offset_a = np.zeros(model.n_joints)
    offset_c = np.zeros(model.n_joints)
    for piece, pt in _pieces(model, trajectory, effectiveness, t_final, rate_hz):
        ca = offset_a + cumulative_simpson(pt.applied**2, x=piece, axis=0, initial=0.0)
        cc = offset_c + cumulative_simpson(pt.commanded**2, x=piece, axis=0, initial=0.0)
        ts.append(piece)
        apps.append(ca)
        cmds.append(cc)
        offset_a, offset_c = ca[-1], cc[-1]
    return np.concatenate(ts), np.concatenate(apps), np.concatenate(cmds)


def perfect_tracking_integrals(
    model: KernelModel, trajectory: Trajectory, effectiveness: Effectiveness | Actuation, t_final: float,
    *, rate_hz: float = 1000.0,
) -> TorqueIntegrals:
    """Per joint ``int_0^T tau_i^2 dt`` of perfect tracking, applied and commanded.

    Parameters
    ----------
    model, trajectory, effectiveness
        As in :func:`perfect_tracking_torque`.
    t_final : float
        Horizon T [s] (> 0).
    rate_hz : float
        Grid density [points per second] (Simpson's rule, ``scipy.integrate.simpson``, on each smooth
        piece of the grid).

    Returns
    -------
    TorqueIntegrals
        ``applied`` and ``commanded``, arrays of shape ``(n,)`` [N^2 m^2 s].

    Examples
    --------
    >>> from adaptarm import ConstantEffectiveness, thesis_ch4_trajectory, two_link_imi
    >>> pt = perfect_tracking_integrals(two_link_imi(), thesis_ch4_trajectory(),
    ...                                 ConstantEffectiveness([-0.75, -0.75]), 2.0)
    >>> round(float(pt.applied[0]), 1), round(float(pt.commanded[0]))
    (31.6, 506)
    """
    applied = np.zeros(model.n_joints)
    commanded = np.zeros(model.n_joints)
    for piece, pt in _pieces(model, trajectory, effectiveness, t_final, rate_hz):
        applied += simpson(pt.applied**2, x=piece, axis=0)
        commanded += simpson(pt.commanded**2, x=piece, axis=0)
    return TorqueIntegrals(t_final=float(t_final), applied=applied, commanded=commanded)


def time_to_reach(t: FloatArray, running: FloatArray, level: float) -> float:
    """First time a running integral reaches ``level`` (linear interpolation; ``nan`` if never).

    Parameters
    ----------
    t : (N,) grid [s]
    running : (N,) non-decreasing running integral on ``t``
    level : float
        The value to reach.

    Returns
    -------
    float
        The time [s], or ``nan`` when ``running`` stays below ``level``.
    """
    running = np.asarray(running, dtype=float)
    k = int(np.searchsorted(running, level))
    if k >= running.size:
        return float("nan")
    if k == 0:
        return float(t[0])
    return float(np.interp(level, running[k - 1 : k + 1], t[k - 1 : k + 1]))
