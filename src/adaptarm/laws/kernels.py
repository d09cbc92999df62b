"""The control and adaptation laws as pure functions of floats and arrays.

These are the single implementation of each equation.  The controller objects in
:mod:`adaptarm.laws.controllers` validate gains and call them; a compiled engine can ``numba.njit``
the same functions (the test-suite does, and checks agreement to round-off).

Notation (thesis chapter 3)::

    e = qd - q,  r = de + mu e                                   (3.2), (3.3)
    u = Yd phi_hat + Kr r + kn rho^2 r + e                       (3.17)
    tau = (I + delta_hat)^-1 u                                   (3.31); SAC: delta_hat = 0
    dphi_hat = Gamma Yd^T r                                      (3.18), (3.32)

The effectiveness update laws, with ``s = +1`` (default, consistent with the proofs) or ``s = -1``
(the signs printed in (3.33) and (3.34)):

    BAC: ddelta_hat_i = s gamma_i (dh_i - dmax_i)(dh_i - dmin_i) r_i tau_i
    PAC: ddelta_hat_i = s gamma_i Proj(dh_i, -s tau_i r_i)

BAC's state is the log-odds of its estimate, ``l_i = log((dh_i - dmin_i) / (dmax_i - dh_i))``.  With
``W_i = dmax_i - dmin_i`` and ``dh = dmin + W sigmoid(l)``, (3.33) becomes ``dl_i/dt = -s gamma_i W_i r_i
tau_i``: no factor that vanishes at a bound, so neither an ODE solver nor a sampled update can stall
on one, and with ``r tau`` held over a sample the forward-Euler step of ``l`` *is* the exact solution
of (3.33) over that sample, for any step size.

Why ``s = +1``: differentiating V1 (3.38) gives (3.41), whose last term equals
``sum_i dtilde_i r_i tau_i`` only if ``ddelta_hat_i = +gamma_i (dh_i - dmax_i)(dh_i - dmin_i) r_i tau_i``;
that cancels the ``-r^T dtilde tau`` of (3.36).  The printed minus sign doubles the term instead.
For PAC, V2 = ... + sum dtilde_i^2 / (2 gamma_i) gives ``-sum dtilde_i ddelta_hat_i / gamma_i``; with
``ddelta_hat = gamma Proj(dh, -tau r)`` the remainder is ``(dh - delta)(Proj(dh, y) - y) <= 0`` by
(3.35) with ``y = -tau r``.  The printed ``-gamma Proj(dh, tau r)`` projects the opposite of the actual
update direction, so the projection scales the wrong half-plane and does not keep the bounds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .._kernel import kernel, with_into_form
from .._validation import FloatArray

if TYPE_CHECKING:  # the parameter structures live beside their controllers (which import this module)
    from .controllers import BACGains, PACGains, PDGains, PlaybackParameters, SACGains

SIGN_PROOF = 1.0
SIGN_AS_PRINTED = -1.0


@kernel
def projection_entry(theta: float, y: float, lower: float, upper: float, eps: float) -> float:
    """One entry of the projection operator with boundary layer ``eps`` (thesis section 3.2).

    ``Proj(theta, y) = (upper - theta) y / eps`` if ``theta > upper - eps`` and ``y > 0``,
    ``(theta - lower) y / eps`` if ``theta < lower + eps`` and ``y < 0``, and ``y`` otherwise.
    """
    if theta > upper - eps and y > 0.0:
        return (upper - theta) * y / eps
    if theta < lower + eps and y < 0.0:
        return (theta - lower) * y / eps
    return y


@kernel
def projection(theta: FloatArray, y: FloatArray, lower: FloatArray, upper: FloatArray, eps: float) -> FloatArray:
    """The component-wise projection operator, :func:`projection_entry` per entry.  It satisfies
    ``(theta - theta*)^T (Proj(theta, y) - y) <= 0`` for ``theta*`` in the shrunk box (3.35)."""
    out = np.empty(y.shape[0])
    for i in range(theta.shape[0]):
        out[i] = projection_entry(theta[i], y[i], lower[i], upper[i], eps)
    return out


@kernel
def rho_value(rho0: float, rho1: float, e: FloatArray) -> float:
    """Bounding function (3.16): ``rho = max(z1, z3) + max(z2, z4) ||e||``; constant when ``rho1 = 0``."""
    squares = 0.0
    for i in range(e.shape[0]):  # not np.linalg.norm: compiled, that is a BLAS call (and its threads)
        squares += e[i] * e[i]
    return rho0 + rho1 * np.sqrt(squares)


@kernel
def filtered_error(e: FloatArray, de: FloatArray, mu: FloatArray) -> FloatArray:
    """r = de + mu e (3.3), with ``mu`` the diagonal of the gain."""
    return de + mu * e


@kernel
def bac_rate(
    delta_hat: FloatArray, lower: FloatArray, upper: FloatArray, gamma: FloatArray, r: FloatArray,
    tau: FloatArray, sign: float,
) -> FloatArray:
    """Bound-based effectiveness update (3.33), sign ``s`` as in the module docstring."""
    return sign * gamma * (delta_hat - upper) * (delta_hat - lower) * r * tau


@kernel
def distance_to_nearer_bound(l, width):  # type: ignore[no-untyped-def]
    """``W e^-|l| / (1 + e^-|l|)``: how far the estimate of log-odds ``l`` lies from the bound ``l``
    points at (floats or arrays)."""
    g = np.exp(-np.abs(l))
    return width * g / (1.0 + g)


@kernel
def bounded_from_log_odds(l: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """``lower + (upper - lower) sigmoid(l)`` (any leading sample axes), evaluated from the nearer
    bound so that an estimate close to a bound keeps its full relative precision
    (:func:`distance_to_nearer_bound`)."""
    near = distance_to_nearer_bound(l, upper - lower)
    return np.where(l >= 0.0, upper - near, lower + near)


@kernel
def bounded_from_log_odds_entry(l: float, lower: float, upper: float) -> float:
    """:func:`bounded_from_log_odds` of one entry (floats), for compiled code that allocates nothing."""
    near = distance_to_nearer_bound(l, upper - lower)
    return upper - near if l >= 0.0 else lower + near


@kernel
def log_odds_of_bounded(x: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """``log((x - lower) / (upper - x))``: the inverse of :func:`bounded_from_log_odds` on the open interval."""
    return np.log(x - lower) - np.log(upper - x)


@kernel
def bac_log_odds_rate(
    lower: FloatArray, upper: FloatArray, gamma: FloatArray, r: FloatArray, tau: FloatArray, sign: float,
) -> FloatArray:
    """(3.33) in log-odds coordinates: ``dl/dt = -s gamma (dmax - dmin) r tau``."""
    return -sign * gamma * (upper - lower) * r * tau


@kernel
def pac_rate_entry(delta_hat: float, lower: float, upper: float, eps: float, gamma: float, r: float, tau: float,
                   sign: float) -> float:
    """Projection-based effectiveness update (3.34) of one joint, sign ``s`` as in the module docstring."""
    return sign * gamma * projection_entry(delta_hat, -sign * tau * r, lower, upper, eps)


@kernel
def pac_rate(
    delta_hat: FloatArray, lower: FloatArray, upper: FloatArray, eps: float, gamma: FloatArray,
    r: FloatArray, tau: FloatArray, sign: float,
) -> FloatArray:
    """(3.34) for every joint (:func:`pac_rate_entry`)."""
    out = np.empty(delta_hat.shape[0])
    for i in range(delta_hat.shape[0]):
        out[i] = pac_rate_entry(delta_hat[i], lower[i], upper[i], eps, gamma[i], r[i], tau[i], sign)
    return out


@kernel
def desired_compensation_into(
    phi_hat: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray, mu: FloatArray, kr: FloatArray,
    kn: float, rho0: float, rho1: float, gamma_phi: FloatArray, u: FloatArray, dphi: FloatArray,
) -> None:
    """The part every desired-compensation law shares, written into ``u`` (3.17) and ``dphi`` (3.18):
    entry by entry, with ``r`` (3.3) taken entry by entry where it is used, so that the compiled loop
    allocates nothing for it."""
    n, p = yd.shape
    rho = rho_value(rho0, rho1, e)
    damping = kn * rho * rho
    for i in range(n):
        r = filtered_error(e[i], de[i], mu[i])
        yphi = 0.0
        for j in range(p):
            yphi += yd[i, j] * phi_hat[j]
        u[i] = yphi + kr[i] * r + damping * r + e[i]
    for j in range(p):
        ytr = 0.0
        for i in range(n):
            ytr += yd[i, j] * filtered_error(e[i], de[i], mu[i])
        dphi[j] = gamma_phi[j] * ytr


@with_into_form(desired_compensation_into)
@kernel
def desired_compensation(
    phi_hat: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray, mu: FloatArray, kr: FloatArray,
    kn: float, rho0: float, rho1: float, gamma_phi: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`desired_compensation_into`, returning ``(u, dphi_hat, r)``."""
    n, p = yd.shape
    u, dphi = np.empty(n), np.empty(p)
    desired_compensation_into(phi_hat, e, de, yd, mu, kr, kn, rho0, rho1, gamma_phi, u, dphi)
    return u, dphi, filtered_error(e, de, mu)


@kernel
def sac_compensation(
    gains: SACGains, phi_hat: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`desired_compensation` with the gains of a :class:`~adaptarm.laws.controllers.SACGains`."""
    return desired_compensation(phi_hat, e, de, yd, gains.mu, gains.kr, gains.kn, gains.rho0, gains.rho1,
                                gains.gamma_phi)


@kernel
def sac_compensation_into(gains: SACGains, phi_hat: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray,
                          u: FloatArray, dphi: FloatArray) -> None:
    """:func:`desired_compensation_into` with the gains of a :class:`~adaptarm.laws.controllers.SACGains`."""
    desired_compensation_into(phi_hat, e, de, yd, gains.mu, gains.kr, gains.kn, gains.rho0, gains.rho1,
                              gains.gamma_phi, u, dphi)


# -- control laws --------------------------------------------------------------------------------
# One kernel per law, ``law(params, x, e, de, yd) -> (tau, dx)``, with ``params`` the controller's
# gains, a NamedTuple read by name (:meth:`~adaptarm.laws.controllers.Controller.kernel_parameters`:
# :class:`~adaptarm.laws.controllers.SACGains`, ``BACGains``, ``PACGains``, ...), ``x`` its state,
# ``e = qd - q``, ``de = dqd - dq`` and ``yd`` the regressor of the controller's model at the desired
# trajectory; and one update per law, ``advance(params, x, dx, h, n_bounded) -> (x_next, hits)``.
# A law may also give the same computation writing into arrays the caller allocated once,
# ``law_into(params, x, e, de, yd, tau, dx)`` and ``advance_into(params, x, dx, h, n_bounded, x_next,
# hits)``, declared on the pure kernel by ``@with_into_form(...)``, which the compiled loop calls so
# that a sample allocates nothing; the built-in pure laws allocate their outputs and call it (each
# equation once).


@kernel
def sac_law_into(params: SACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray,
                 tau: FloatArray, dx: FloatArray) -> None:
    """SAC (3.17)-(3.18) into ``tau``, ``dx``; ``params`` a :class:`~adaptarm.laws.controllers.SACGains`,
    ``x = phi_hat``."""
    sac_compensation_into(params, x, e, de, yd, tau, dx)


@with_into_form(sac_law_into)
@kernel
def sac_law(params: SACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """SAC (3.17)-(3.18): :func:`sac_law_into`, returning ``(tau, dx)``."""
    tau, dx = np.empty(e.shape[0]), np.empty(x.shape[0])
    sac_law_into(params, x, e, de, yd, tau, dx)
    return tau, dx


@kernel
def bac_law_into(params: BACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray,
                 tau: FloatArray, dx: FloatArray) -> None:
    """BAC (3.31)-(3.33) with its estimate in log-odds, into ``tau``, ``dx``; ``params`` a
    :class:`~adaptarm.laws.controllers.BACGains`, ``x = [phi_hat, l]``."""
    lower, upper = params.delta_min, params.delta_max
    p = yd.shape[1]
    n = e.shape[0]
    sac_compensation_into(params.sac, x[:p], e, de, yd, tau, dx[:p])  # u in tau
    for i in range(n):
        tau[i] = tau[i] / (1.0 + bounded_from_log_odds_entry(x[p + i], lower[i], upper[i]))  # (3.31)
        r = filtered_error(e[i], de[i], params.sac.mu[i])
        dx[p + i] = bac_log_odds_rate(lower[i], upper[i], params.gamma_delta[i], r, tau[i], params.sign)


@with_into_form(bac_law_into)
@kernel
def bac_law(params: BACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """BAC: :func:`bac_law_into`, returning ``(tau, dx)``."""
    tau, dx = np.empty(e.shape[0]), np.empty(x.shape[0])
    bac_law_into(params, x, e, de, yd, tau, dx)
    return tau, dx


@kernel
def pac_law_into(params: PACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray,
                 tau: FloatArray, dx: FloatArray) -> None:
    """PAC (3.31), (3.32), (3.34) into ``tau``, ``dx``; ``params`` a
    :class:`~adaptarm.laws.controllers.PACGains`, ``x = [phi_hat, delta_hat]``."""
    p = yd.shape[1]
    n = e.shape[0]
    sac_compensation_into(params.sac, x[:p], e, de, yd, tau, dx[:p])  # u in tau
    for i in range(n):
        tau[i] = tau[i] / (1.0 + x[p + i])  # (3.31)
        r = filtered_error(e[i], de[i], params.sac.mu[i])
        dx[p + i] = pac_rate_entry(x[p + i], params.delta_min[i], params.delta_max[i], params.epsilon,
                                   params.gamma_delta[i], r, tau[i], params.sign)


@with_into_form(pac_law_into)
@kernel
def pac_law(params: PACGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """PAC: :func:`pac_law_into`, returning ``(tau, dx)``."""
    tau, dx = np.empty(e.shape[0]), np.empty(x.shape[0])
    pac_law_into(params, x, e, de, yd, tau, dx)
    return tau, dx


@kernel
def pd_law(params: PDGains, x: FloatArray, e: FloatArray, de: FloatArray, yd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """PD baseline ``tau = kp e + kd de``; ``params`` a :class:`~adaptarm.laws.controllers.PDGains`, no state."""
    return params.kp * e + params.kd * de, np.zeros(0)


@kernel
def playback_law(params: PlaybackParameters, x: FloatArray, e: FloatArray, de: FloatArray,
                 yd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:class:`~adaptarm.laws.controllers.Playback`: row ``k`` of the torque table ``params.torque`` (N
    rows; the last beyond it), whatever the error, where the state ``x[0] = k / N`` counts the samples (a
    fraction, so that it stays within any state bound however long the table)."""
    table = params.torque
    rows = table.shape[0]
    k = int(min(max(x[0] * rows + 0.5, 0.0), rows - 1.0))
    return table[k].copy(), np.zeros(1)


@kernel
def playback_advance(params: PlaybackParameters, x: FloatArray, dx: FloatArray, h: float,
                     n_bounded: int) -> tuple[FloatArray, FloatArray]:
    """The playback's sample counter: ``x[0] + 1 / N`` per sample (its rounding error, about ``k`` ulps,
    stays far below the half row :func:`playback_law` rounds to)."""
    return x + 1.0 / params.torque.shape[0], np.zeros(n_bounded)


@kernel
def euler_advance_into(params, x: FloatArray, dx: FloatArray, h: float, n_bounded: int, x_next: FloatArray,
                       hits: FloatArray) -> None:
    """Forward Euler ``x + h dx`` into ``x_next`` (exact for BAC's log-odds with ``r tau`` held); never
    enforces a bound, so ``hits`` are zeros (and reads no parameter: any controller's, a user's plain tuple
    included)."""
    for i in range(x.shape[0]):
        x_next[i] = x[i] + h * dx[i]
    for i in range(n_bounded):
        hits[i] = 0.0


@with_into_form(euler_advance_into)
@kernel
def euler_advance(params, x: FloatArray, dx: FloatArray, h: float, n_bounded: int) -> tuple[FloatArray, FloatArray]:
    """:func:`euler_advance_into`, returning ``(x_next, hits)``."""
    x_next, hits = np.empty(x.shape[0]), np.empty(n_bounded)
    euler_advance_into(params, x, dx, h, n_bounded, x_next, hits)
    return x_next, hits


@kernel
def pac_advance_into(params: PACGains, x: FloatArray, dx: FloatArray, h: float, n_bounded: int, x_next: FloatArray,
                     hits: FloatArray) -> None:
    """PAC's update into ``x_next``, ``hits``: forward Euler clipped onto ``[params.delta_min,
    params.delta_max]`` (:func:`clipped_euler_step_into`)."""
    clipped_euler_step_into(x, dx, h, x.shape[0] - n_bounded, params.delta_min, params.delta_max, x_next, hits)


@with_into_form(pac_advance_into)
@kernel
def pac_advance(params: PACGains, x: FloatArray, dx: FloatArray, h: float, n_bounded: int) -> tuple[FloatArray, FloatArray]:
    """:func:`pac_advance_into`, returning ``(x_next, hits)``."""
    x_next, hits = np.empty(x.shape[0]), np.empty(n_bounded)
    pac_advance_into(params, x, dx, h, n_bounded, x_next, hits)
    return x_next, hits


@kernel
def clipped_euler_step_into(
    x: FloatArray, dx: FloatArray, h: float, start: int, lower: FloatArray, upper: FloatArray, out: FloatArray,
    hits: FloatArray,
) -> None:
    """Forward-Euler step ``out = x + h dx`` that keeps ``out[start:start+n]`` inside ``[lower, upper]`` (PAC).

    ``hits``, per bounded component: 1.0 where the Euler step left the bounds and was clipped (0.0
    elsewhere).  The projection guarantees the bounds only for an infinitesimal step; a finite step can
    jump through the boundary layer.  Clipping onto the closed box is safe for PAC because the
    projection lets an estimate on a bound move back inside.
    """
    for i in range(x.shape[0]):
        out[i] = x[i] + h * dx[i]
    for i in range(lower.shape[0]):
        v = out[start + i]
        hits[i] = 0.0
        if v < lower[i]:
            out[start + i] = lower[i]
            hits[i] = 1.0
        elif v > upper[i]:
            out[start + i] = upper[i]
            hits[i] = 1.0


@with_into_form(clipped_euler_step_into)
@kernel
def clipped_euler_step(
    x: FloatArray, dx: FloatArray, h: float, start: int, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`clipped_euler_step_into`, returning the new state and the hits."""
    out, hits = np.empty(x.shape[0]), np.empty(lower.shape[0])
    clipped_euler_step_into(x, dx, h, start, lower, upper, out, hits)
    return out, hits
