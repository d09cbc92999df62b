"""The chapter 4 sampled-data PAC loop written by hand with scalars: the reference for the loop's limit.

Same system and semantics as adaptarm's sampled-data engine (IMI two-link arm, trajectory (4.1),
PAC (3.31), (3.32), (3.34) with the proof-consistent sign, forward-Euler adaptation clipped onto the
bounds, zero-order-hold torque, one RK4 plant step per sample), with no arrays inside the step and
no generality: what a person writes to make one study fast.  ``make bench`` compiles it with numba
and times it beside adaptarm; ``tests/test_benchmark_reference.py`` runs it as plain Python and checks
that it reproduces adaptarm's run, so the benchmark compares like with like.

Not part of the package: the model, laws and loop of adaptarm exist once, in ``src/adaptarm``.
"""

from __future__ import annotations

import math

import numpy as np

from adaptarm._kernel import kernel  # register_jitable: plain Python here, inlined when compiled


@kernel
def _plant(q2, dq1, dq2, t1, t2, p1, p2, p3, fd1, fd2):
    # M ddq = tau - C dq - F dq for M = [[p1 + 2 p3 c2, p2 + p3 c2], [p2 + p3 c2, p2]]
    c2, s2 = math.cos(q2), math.sin(q2)
    m11, m12, m22 = p1 + 2.0 * p3 * c2, p2 + p3 * c2, p2
    b1 = t1 + p3 * s2 * (2.0 * dq1 * dq2 + dq2 * dq2) - fd1 * dq1
    b2 = t2 - p3 * s2 * dq1 * dq1 - fd2 * dq2
    det = m11 * m22 - m12 * m12
    return (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det


@kernel
def _desired(t, a1, a2, w, c):
    s, co = math.sin(w * t), math.cos(w * t)
    ex = math.exp(-c * t**3)
    g, dg, ddg = 1.0 - ex, 3.0 * c * t**2 * ex, (6.0 * c * t - 9.0 * c * c * t**4) * ex
    base = (s * g, w * co * g + s * dg, -w * w * s * g + 2.0 * w * co * dg + s * ddg)
    return a1 * base[0], a2 * base[0], a1 * base[1], a2 * base[1], a1 * base[2], a2 * base[2]


@kernel
def _proj(theta, y, lo, hi, eps):
    if theta > hi - eps and y > 0.0:
        return (hi - theta) * y / eps
    if theta < lo + eps and y < 0.0:
        return (theta - lo) * y / eps
    return y


def run_pac(n_samples, h, theta, phi0, delta, gains, bounds):
    """Run the loop; returns ``q`` (n_samples + 1, 2), ``tau`` (same) and ``delta_hat`` (same).

    ``theta = (p1, p2, p3, fd1, fd2)`` true plant; ``phi0`` initial estimate; ``delta`` true deficiency
    (both joints); ``gains = (kr1, kr2, mu, kn, rho, gamma_phi, gamma_delta)``; ``bounds = (lo, hi, eps)``.
    """
    p1, p2, p3, fd1, fd2 = theta
    kr1, kr2, mu, kn, rho, gph, gde = gains
    lo, hi, eps = bounds
    a1, a2, w, c = 0.7, 1.2, 1.0, 0.3
    f0, f1, f2, f3, f4 = phi0
    d1 = d2 = 0.5 * (lo + hi)
    q1, q2, dq1, dq2 = 0.5, 0.5, 0.0, 0.0
    q_rec = np.empty((n_samples + 1, 2))
    tau_rec = np.empty((n_samples + 1, 2))
    d_rec = np.empty((n_samples + 1, 2))
    lam = 1.0 + delta
    for k in range(n_samples + 1):
        t = k * h
        q_rec[k, 0], q_rec[k, 1] = q1, q2
        d_rec[k, 0], d_rec[k, 1] = d1, d2
        qd1, qd2, vd1, vd2, ad1, ad2 = _desired(t, a1, a2, w, c)
        e1, e2 = qd1 - q1, qd2 - q2
        r1, r2 = vd1 - dq1 + mu * e1, vd2 - dq2 + mu * e2
        cd, sd = math.cos(qd2), math.sin(qd2)
        # regressor at the desired trajectory, phi = [p1, p2, p3, fd1, fd2]
        y13 = 2.0 * cd * ad1 + cd * ad2 - 2.0 * sd * vd1 * vd2 - sd * vd2 * vd2
        y23 = cd * ad1 + sd * vd1 * vd1
        damp = kn * rho * rho
        u1 = ad1 * f0 + ad2 * f1 + y13 * f2 + vd1 * f3 + (kr1 + damp) * r1 + e1
        u2 = (ad1 + ad2) * f1 + y23 * f2 + vd2 * f4 + (kr2 + damp) * r2 + e2
        t1, t2 = u1 / (1.0 + d1), u2 / (1.0 + d2)
        tau_rec[k, 0], tau_rec[k, 1] = t1, t2
        if k == n_samples:
            break
        g0, g1, g2, g3, g4 = ad1 * r1, ad2 * r1 + (ad1 + ad2) * r2, y13 * r1 + y23 * r2, vd1 * r1, vd2 * r2
        dd1 = gde * _proj(d1, -t1 * r1, lo, hi, eps)
        dd2 = gde * _proj(d2, -t2 * r2, lo, hi, eps)
        f0, f1, f2, f3, f4 = f0 + h * gph * g0, f1 + h * gph * g1, f2 + h * gph * g2, f3 + h * gph * g3, f4 + h * gph * g4
        d1 = min(max(d1 + h * dd1, lo), hi)
        d2 = min(max(d2 + h * dd2, lo), hi)
        # one RK4 step of the plant with the held torque
        a1t, a2t = lam * t1, lam * t2
        k1a, k1b = _plant(q2, dq1, dq2, a1t, a2t, p1, p2, p3, fd1, fd2)
        k2a, k2b = _plant(q2 + 0.5 * h * dq2, dq1 + 0.5 * h * k1a, dq2 + 0.5 * h * k1b, a1t, a2t, p1, p2, p3, fd1, fd2)
        k3a, k3b = _plant(q2 + 0.5 * h * (dq2 + 0.5 * h * k1b), dq1 + 0.5 * h * k2a, dq2 + 0.5 * h * k2b, a1t, a2t,
                          p1, p2, p3, fd1, fd2)
        k4a, k4b = _plant(q2 + h * (dq2 + 0.5 * h * k2b), dq1 + h * k3a, dq2 + h * k3b, a1t, a2t, p1, p2, p3, fd1, fd2)
        v1 = (dq1, dq1 + 0.5 * h * k1a, dq1 + 0.5 * h * k2a, dq1 + h * k3a)
        v2 = (dq2, dq2 + 0.5 * h * k1b, dq2 + 0.5 * h * k2b, dq2 + h * k3b)
        q1 += h / 6.0 * (v1[0] + 2.0 * v1[1] + 2.0 * v1[2] + v1[3])
        q2 += h / 6.0 * (v2[0] + 2.0 * v2[1] + 2.0 * v2[2] + v2[3])
        dq1 += h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        dq2 += h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    return q_rec, tau_rec, d_rec


def compiled():
    """``run_pac`` compiled by numba (cached on disk beside this file)."""
    import numba

    return numba.njit(cache=True)(run_pac)
