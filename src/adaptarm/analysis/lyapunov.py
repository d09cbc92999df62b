"""Closed-form Lyapunov derivatives of the thesis's proofs, for checking simulated runs.

Along any closed-loop trajectory the proofs of Theorems 1 and 2 give::

    dV/dt = r^T X - r^T Kr r - kn rho^2 ||r||^2 - e^T mu e + residual                  (3.42)
    X     = M(q)(ddqd + mu de) + C(q, dq)(dqd + mu e) + G(q) + F(dq) - Yd(qd, dqd, ddqd) phi  (3.28)

with ``residual = 0`` for BAC with the proof-consistent update (V1 of (3.38)), ``residual <= 0`` for PAC
(V2 of (3.45), by the projection property (3.35); :func:`residual_terms` gives it exactly),
``residual = -2 sum dtilde_i r_i tau_i`` for BAC with the printed sign of (3.33), and ``residual =
-sum delta_i r_i tau_i`` for SAC (which ignores Lambda).  These closed forms use the true model and are
independent of the simulator's code path
(they never call the controller's update law).
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from ..laws.controllers import BAC, PAC, SAC, AdaptiveController
from ..models.base import KernelModel


def auxiliary_term(
    model: KernelModel, q: FloatArray, dq: FloatArray, qd: FloatArray, dqd: FloatArray, ddqd: FloatArray,
    mu: FloatArray,
) -> FloatArray:
    """X of (3.28), computed with the true model."""
    k, th = model.kernels, model.theta
    e, de = qd - q, dqd - dq
    yd_phi = k.regressor(th, qd, dqd, ddqd) @ model.parameters
    return (
        k.inertia(th, q) @ (ddqd + mu * de) + k.coriolis(th, q, dq) @ (dqd + mu * e)
        + k.gravity(th, q) + k.friction(th, dq) - yd_phi
    )


def lyapunov_rate_closed_form(
    model: KernelModel, ctrl: AdaptiveController, q: FloatArray, dq: FloatArray,
    qd: FloatArray, dqd: FloatArray, ddqd: FloatArray,
) -> float:
    """``r^T X - r^T Kr r - kn rho^2 ||r||^2 - e^T mu e``: the right side of (3.42) / bound of (3.47)."""
    e, de = qd - q, dqd - dq
    r = de + ctrl.mu * e
    rho = ctrl.rho(e)
    x_aux = auxiliary_term(model, q, dq, qd, dqd, ddqd, ctrl.mu)
    return float(r @ x_aux - r @ (ctrl.kr * r) - ctrl.kn * rho**2 * (r @ r) - e @ (ctrl.mu * e))


def projection_reference(theta: FloatArray, y: FloatArray, lower: FloatArray, upper: FloatArray, eps: float) -> FloatArray:
    """The projection operator of section 3.2 written again, vectorised, independently of the
    controller's kernel (:func:`adaptarm.laws.kernels.projection`), so that the analysis does not share
    a bug with the code it checks."""
    theta, y = np.asarray(theta, float), np.asarray(y, float)
    top = (theta > upper - eps) & (y > 0.0)
    bottom = (theta < lower + eps) & (y < 0.0)
    return np.where(top, (upper - theta) * y / eps, np.where(bottom, (theta - lower) * y / eps, y))


def residual_terms(
    ctrl: AdaptiveController, r: FloatArray, tau: FloatArray, delta_hat: FloatArray, delta: FloatArray
) -> dict[str, float]:
    """The terms by which the analysis says ``dV/dt`` differs from the closed form (3.42), by name.

    Derived from V (SAC), V1 (3.38) or V2 (3.45) and the configured update law, with ``dtilde = delta
    - delta_hat``; none of them calls the controller's code:

    - SAC: ``-sum delta r tau``, the effectiveness that SAC ignores (its standard proof assumes Lambda = I);
    - BAC: ``-(1 - s) sum dtilde r tau``: zero with the proof's sign ``s = +1``, ``-2 sum dtilde r tau``
      with the printed sign of (3.33), which doubles the term the update should cancel;
    - PAC: ``-sum dtilde (r tau + s Proj(delta_hat, -s tau r))``.  With ``s = +1`` it is the projection
      remainder ``(delta_hat - delta)^T (Proj(y) - y) <= 0`` (3.35), ``y = -tau r``; with the printed
      sign it is ``-(delta_hat - delta)^T (Proj(z) - z) >= 0``, ``z = tau r``, wherever the projection acts.

    The proof's conclusion needs their sum to be zero (BAC, SAC) or non-positive (PAC).
    """
    if isinstance(ctrl, PAC):
        y = -ctrl.sign * tau * r
        proj = projection_reference(delta_hat, y, ctrl.lower, ctrl.upper, ctrl.eps)
        term = -np.sum((delta - delta_hat) * (r * tau + ctrl.sign * proj))
        name = ("projection remainder (delta_hat - delta)^T (Proj(delta_hat, -tau r) + tau r)" if ctrl.update_sign == "proof"
                else "projection remainder of the printed (3.34), -(delta_hat - delta)^T (Proj(delta_hat, tau r) - tau r)")
        return {name: float(term)}
    if isinstance(ctrl, BAC):
        if ctrl.update_sign == "proof":
            return {}
        return {"-2 sum (delta - delta_hat) r tau (printed sign of (3.33))": float(-2.0 * np.sum((delta - delta_hat) * r * tau))}
    if isinstance(ctrl, SAC):
        return {"-sum delta r tau (the effectiveness SAC ignores)": float(-np.sum(delta * r * tau))}
    raise TypeError(f"no Lyapunov analysis for {type(ctrl).__name__}")


def expected_residual(
    ctrl: AdaptiveController, r: FloatArray, tau: FloatArray, delta_hat: FloatArray, delta: FloatArray
) -> float:
    """The exact residual ``dV/dt - closed form`` predicted by the analysis (sum of :func:`residual_terms`)."""
    return float(sum(residual_terms(ctrl, r, tau, delta_hat, delta).values()))
