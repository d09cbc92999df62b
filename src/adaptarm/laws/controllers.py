"""Controller objects: validated gains around the pure laws of :mod:`adaptarm.laws.kernels`.

Every controller threads its state explicitly (diffrax style)::

    x0 = ctrl.init()
    tau, dx = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)   # pure: no hidden state changes
    x1, hits = ctrl.advance(x, dx, h)                    # sampled-data update, bounds enforced

``evaluate`` is safe inside an adaptive ODE solver (the continuous mode calls it at every stage);
``advance`` is the discrete update used at the controller's sample instants.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_diagonal, as_positive_scalar, as_vector, check_bounds, check_within
from ..errors import GainConditionWarning, ParameterError
from ..models.base import KernelModel, inverse_dynamics_kernel
from . import kernels as K

UpdateSign = Literal["proof", "as_printed"]


def gain_condition_margin(kr: ArrayLike, mu: ArrayLike, kn: float) -> float:
    """Margin of the sufficient condition (3.37): ``min(lmin(Kr), lmin(mu)) - 1/(4 kn)``.

    Positive means the condition holds; the value is the constant ``kappa`` of (3.44).

    Examples
    --------
    >>> round(gain_condition_margin([0.55, 0.6], [1.5, 1.5], 0.5), 6)
    0.05
    """
    return float(min(np.min(kr), np.min(mu)) - 1.0 / (4.0 * kn))


class Controller(ABC):
    """Base class: a feedback law ``tau = k(x, t, q, dq, reference)`` with state ``x``."""

    name: str = "controller"

    def __init__(self, model: KernelModel, mu: ArrayLike) -> None:
        self.model = model
        self.n_joints = model.n_joints
        self.mu = as_diagonal("mu", mu, self.n_joints)

    # -- state layout -------------------------------------------------------------------------
    n_phi: int = 0
    n_delta: int = 0

    @property
    def n_state(self) -> int:
        return self.n_phi + self.n_delta

    def init(self) -> FloatArray:
        """Initial controller state."""
        return np.zeros(self.n_state)

    def phi_hat(self, x: FloatArray) -> FloatArray:
        """Parameter estimate from a state (or a batch of states, leading sample axes)."""
        return np.asarray(x)[..., : self.n_phi]

    def delta_hat(self, x: FloatArray) -> FloatArray:
        """Effectiveness estimate from a state (or a batch of states); zeros where not estimated."""
        x = np.asarray(x)
        if self.n_delta == 0:
            return np.zeros(x.shape[:-1] + (self.n_joints,))
        return x[..., self.n_phi : self.n_phi + self.n_delta]

    def state_signals(self, x: FloatArray) -> dict[str, FloatArray]:
        """Named state groups recorded beside ``phi_hat`` and ``delta_hat`` (batch of states in, arrays out)."""
        return {}

    # -- laws ---------------------------------------------------------------------------------
    @abstractmethod
    def evaluate(
        self, x: FloatArray, t: float, q: FloatArray, dq: FloatArray,
        qd: FloatArray, dqd: FloatArray, ddqd: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Commanded torque and state derivative (pure)."""

    def advance(self, x: FloatArray, dx: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        """State after one sample period ``h`` (forward Euler); returns ``(x_next, bound_hits)``."""
        return x + h * dx, np.zeros(self.n_delta)

    def filtered_error(self, e: FloatArray, de: FloatArray) -> FloatArray:
        return K.filtered_error(e, de, self.mu)

    def settings(self) -> dict[str, Any]:
        """Every gain and option, for reports and summaries."""
        return {"controller": self.name, "mu": self.mu.tolist()}


class AdaptiveController(Controller):
    """Desired-compensation adaptive controller; base of :class:`SAC`, :class:`BAC` and :class:`PAC`.

    Parameters
    ----------
    model : KernelModel
        Supplies the regressor structure Y (its parameter values are not used).
    kr, mu : scalar, vector or diagonal matrix
        Feedback gain K_r and error-filter gain mu, entries > 0.
    kn : float
        Nonlinear damping gain k_n > 0.
    gamma_phi : scalar, vector or diagonal matrix
        Parameter learning rates Gamma (one per regressor parameter), entries > 0.
    rho : float, optional
        Constant bound rho >= 0 (chapter 4 uses 0.35).  Ignored if ``zeta`` is given.
    zeta : 4 floats, optional
        (zeta1, zeta2, zeta3, zeta4) > 0 of the bounding function (3.16):
        ``rho = max(zeta1, zeta3) + max(zeta2, zeta4) ||e||``.
    phi_hat0 : vector, optional
        Initial parameter estimate (default zeros).
    strict : bool
        Raise instead of warning when the gain condition (3.37) fails.
    """

    estimator: int = K.ESTIMATOR_NONE

    def __init__(
        self,
        model: KernelModel,
        *,
        kr: ArrayLike,
        mu: ArrayLike,
        kn: float,
        gamma_phi: ArrayLike,
        rho: float = 0.0,
        zeta: ArrayLike | None = None,
        phi_hat0: ArrayLike | None = None,
        strict: bool = False,
    ) -> None:
        super().__init__(model, mu)
        n = self.n_joints
        self.n_phi = model.n_parameters
        self.kr = as_diagonal("kr", kr, n)
        self.kn = as_positive_scalar("kn", kn)
        self.gamma_phi = as_diagonal("gamma_phi", gamma_phi, self.n_phi)
        if zeta is None:
            self.rho0 = as_positive_scalar("rho", rho, allow_zero=True)
            self.rho1 = 0.0
            self.zeta: FloatArray | None = None
        else:
            z = as_vector("zeta", zeta, 4)
            if np.any(z <= 0):
                raise ParameterError("zeta", f"entries must be > 0, got {z.tolist()}")
            self.zeta = z
            self.rho0 = float(max(z[0], z[2]))
            self.rho1 = float(max(z[1], z[3]))
        self.phi_hat0 = (
            np.zeros(self.n_phi) if phi_hat0 is None else as_vector("phi_hat0", phi_hat0, self.n_phi)
        )
        self.strict = bool(strict)
        self.gain_margin = gain_condition_margin(self.kr, self.mu, self.kn)
        if self.gain_margin <= 0.0:
            msg = (
                f"gain condition (3.37) violated: min(lmin(kr), lmin(mu)) = "
                f"{min(self.kr.min(), self.mu.min()):.6g} must exceed 1/(4 kn) = {1 / (4 * self.kn):.6g} "
                f"(margin {self.gain_margin:.6g})"
            )
            if self.strict:
                raise ParameterError("kr", msg)
            warnings.warn(msg, GainConditionWarning, stacklevel=3)
        # Bounds are set by the subclasses that estimate delta.
        self.lower = np.zeros(n)
        self.upper = np.zeros(n)
        self.eps = 1.0
        self.sign = K.SIGN_PROOF
        self.gamma_delta = np.ones(n)

    def init(self) -> FloatArray:
        return self.phi_hat0.copy()

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):  # type: ignore[override]
        yd = self.model.kernels.regressor(self.model.theta, qd, dqd, ddqd)
        tau, dx, _ = K.adaptive_law(
            x, qd - q, dqd - dq, yd, self.mu, self.kr, self.kn, self.rho0, self.rho1,
            self.gamma_phi, self.gamma_delta, self.lower, self.upper, self.eps, self.estimator, self.sign,
        )
        return tau, dx

    def rho(self, e: FloatArray) -> float:
        return K.rho_value(self.rho0, self.rho1, e)

    def lyapunov(
        self, x: FloatArray, inertia: FloatArray, e: FloatArray, r: FloatArray,
        phi_true: FloatArray, delta_true: FloatArray,
    ) -> Any:
        """Lyapunov function of the closed loop (SAC: the usual V; BAC: V1 (3.38); PAC: V2 (3.45)).

        Works on one sample or on a batch (leading sample axis on ``x``, ``inertia``, ``e``, ``r``,
        ``delta_true``); returns a float or an array.
        """
        x = np.asarray(x)
        phi_tilde = phi_true - x[..., : self.n_phi]
        v = (
            0.5 * np.einsum("...i,...ij,...j->...", r, inertia, r) + 0.5 * np.sum(e * e, axis=-1)
            + 0.5 * np.sum(phi_tilde * phi_tilde / self.gamma_phi, axis=-1)
            + self._delta_lyapunov(x[..., self.n_phi : self.n_phi + self.n_delta], delta_true)
        )
        return float(v) if np.ndim(v) == 0 else v

    def _delta_lyapunov(self, x_delta: FloatArray, delta_true: FloatArray) -> Any:
        """The effectiveness part of V from the raw effectiveness state (delta_hat, or its log-odds for BAC)."""
        return 0.0

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(
            kr=self.kr.tolist(), kn=self.kn, gamma_phi=self.gamma_phi.tolist(),
            rho=self.rho0 if self.zeta is None else None,
            zeta=None if self.zeta is None else self.zeta.tolist(),
            phi_hat0=self.phi_hat0.tolist(), gain_margin=self.gain_margin,
        )
        return out


class SAC(AdaptiveController):
    """Standard desired-compensation adaptive controller (3.17)-(3.18); ignores Lambda.

    Examples
    --------
    >>> from adaptarm.models import two_link_imi
    >>> ctrl = SAC(two_link_imi(), kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
    >>> x = ctrl.init()
    >>> tau, dx = ctrl.evaluate(x, 0.0, np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2), np.zeros(2))
    >>> tau.round(4).tolist()  # (Kr mu + kn rho^2 mu + 1) e with phi_hat = 0
    [1.9169, 1.9919]
    """

    name = "sac"


class _EffectivenessEstimating(AdaptiveController):
    """Shared construction of BAC and PAC: bounds, initial estimate, learning rate, update sign."""

    def __init__(
        self,
        model: KernelModel,
        *,
        gamma_delta: ArrayLike,
        delta_min: ArrayLike,
        delta_max: ArrayLike,
        delta_hat0: ArrayLike | None = None,
        update_sign: UpdateSign = "proof",
        **gains: Any,
    ) -> None:
        super().__init__(model, **gains)
        n = self.n_joints
        self.n_delta = n
        self.gamma_delta = as_diagonal("gamma_delta", gamma_delta, n)
        self.lower = as_vector("delta_min", delta_min, n)
        self.upper = as_vector("delta_max", delta_max, n)
        check_bounds("delta_min", self.lower, "delta_max", self.upper, floor=-1.0)
        if update_sign not in ("proof", "as_printed"):
            raise ParameterError("update_sign", f"must be 'proof' or 'as_printed', got {update_sign!r}")
        self.update_sign: UpdateSign = update_sign
        self.sign = K.SIGN_PROOF if update_sign == "proof" else K.SIGN_AS_PRINTED
        d0 = 0.5 * (self.lower + self.upper) if delta_hat0 is None else as_vector("delta_hat0", delta_hat0, n)
        self._check_initial_estimate(d0)
        self.delta_hat0 = d0

    def _check_initial_estimate(self, d0: FloatArray) -> None:
        check_within("delta_hat0", d0, self.lower, self.upper, strict=False)

    def init(self) -> FloatArray:
        return np.concatenate([self.phi_hat0, self.delta_hat0])

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(
            gamma_delta=self.gamma_delta.tolist(), delta_min=self.lower.tolist(),
            delta_max=self.upper.tolist(), delta_hat0=self.delta_hat0.tolist(), update_sign=self.update_sign,
        )
        return out


class BAC(_EffectivenessEstimating):
    """Bound-based adaptive controller (3.31)-(3.33).

    The estimate must start strictly inside ``(delta_min, delta_max)``: the bounds are equilibria of
    (3.33) and the log terms of V1 are infinite there.  The controller's state holds the *log-odds*
    of the estimate, ``l = log((delta_hat - delta_min) / (delta_max - delta_hat))``, in which (3.33)
    reads ``dl/dt = -s gamma (delta_max - delta_min) r tau`` (:func:`adaptarm.laws.kernels.bac_log_odds_rate`).
    With ``r tau`` held over a sample, the sampled-data update ``l + h dl/dt`` is the exact solution of
    (3.33) over the sample for any step size, and no update can stall next to a bound (in the
    estimate's own coordinates the rate there rounds to zero).  The continuous mode integrates ``l``
    too.  ``delta_hat(x)`` converts back; the log-odds are recorded as ``delta_log_odds``.
    """

    name = "bac"
    estimator = K.ESTIMATOR_BOUND

    def _check_initial_estimate(self, d0: FloatArray) -> None:
        check_within("delta_hat0", d0, self.lower, self.upper, strict=True)

    def init(self) -> FloatArray:
        return np.concatenate([self.phi_hat0, K.log_odds_of_bounded(self.delta_hat0, self.lower, self.upper)])

    def delta_hat(self, x: FloatArray) -> FloatArray:
        return K.bounded_from_log_odds(np.asarray(x)[..., self.n_phi : self.n_phi + self.n_delta], self.lower, self.upper)

    def state_signals(self, x: FloatArray) -> dict[str, FloatArray]:
        return {"delta_log_odds": np.asarray(x)[..., self.n_phi : self.n_phi + self.n_delta]}

    def _delta_lyapunov(self, x_delta: FloatArray, delta_true: FloatArray) -> Any:
        # V1's log terms in the log-odds l: log((dmax - dh)/W) = -log(1 + e^l), log((dh - dmin)/W)
        # = -log(1 + e^-l); finite for every finite l, however close the estimate is to a bound.
        width = self.upper - self.lower
        sigma = (delta_true - self.upper) / width
        log_a = -np.logaddexp(0.0, x_delta)
        log_b = -np.logaddexp(0.0, -x_delta)
        terms = sigma / self.gamma_delta * log_a - (sigma + 1.0) / self.gamma_delta * log_b
        return np.sum(terms, axis=-1)


class PAC(_EffectivenessEstimating):
    """Projection-based adaptive controller (3.31), (3.32), (3.34).

    ``epsilon`` is the boundary layer of the projection operator (0 < epsilon < (delta_max -
    delta_min) / 2).  The sampled-data update clips the estimate to ``[delta_min, delta_max]``.
    V2 is used with ``1/(2 gamma)`` weights: the thesis prints ``1/gamma`` in (3.45) but differentiates
    it as if the half were there (3.46).
    """

    name = "pac"
    estimator = K.ESTIMATOR_PROJECTION

    def __init__(self, model: KernelModel, *, epsilon: float = 0.01, **kwargs: Any) -> None:
        super().__init__(model, **kwargs)
        eps = as_positive_scalar("epsilon", epsilon)
        half = float(np.min(self.upper - self.lower)) / 2.0
        if eps >= half:
            raise ParameterError("epsilon", f"must be in (0, {half:.6g}) (half the narrowest bound interval), got {eps}")
        self.eps = eps

    def advance(self, x, dx, h):  # type: ignore[override]
        return K.clipped_euler_step(x, dx, h, self.n_phi, self.lower, self.upper)

    def _delta_lyapunov(self, x_delta: FloatArray, delta_true: FloatArray) -> Any:
        dt = delta_true - x_delta
        return np.sum(dt * dt / (2.0 * self.gamma_delta), axis=-1)

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out["epsilon"] = self.eps
        return out


class PD(Controller):
    """PD baseline ``tau = kp e + kd de`` (recorded filtered error uses ``mu = kp / kd``).

    Examples
    --------
    >>> from adaptarm.models import two_link_imi
    >>> PD(two_link_imi(), kp=[10, 5], kd=[2, 1]).mu.tolist()
    [5.0, 5.0]
    """

    name = "pd"

    def __init__(self, model: KernelModel, *, kp: ArrayLike, kd: ArrayLike) -> None:
        kp_v = as_diagonal("kp", kp, model.n_joints)
        kd_v = as_diagonal("kd", kd, model.n_joints)
        super().__init__(model, kp_v / kd_v)
        self.kp, self.kd = kp_v, kd_v

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):  # type: ignore[override]
        return self.kp * (qd - q) + self.kd * (dqd - dq), np.zeros(0)

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(kp=self.kp.tolist(), kd=self.kd.tolist())
        return out


class ComputedTorque(Controller):
    """Computed-torque baseline with a nominal model: ``tau = M_n v + C_n dq + G_n + F_n``,
    ``v = ddqd + kd de + kp e``.  ``nominal`` defaults to the model itself (perfect knowledge of the
    rigid body, none of Lambda).  Recorded filtered error uses ``mu = kp / kd``.
    """

    name = "ct"

    def __init__(
        self, model: KernelModel, *, kp: ArrayLike, kd: ArrayLike, nominal: KernelModel | None = None
    ) -> None:
        kp_v = as_diagonal("kp", kp, model.n_joints)
        kd_v = as_diagonal("kd", kd, model.n_joints)
        super().__init__(model, kp_v / kd_v)
        self.kp, self.kd = kp_v, kd_v
        self.nominal = model if nominal is None else nominal
        if self.nominal.n_joints != model.n_joints:
            raise ParameterError("nominal", f"must have {model.n_joints} joints, got {self.nominal.n_joints}")

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):  # type: ignore[override]
        v = ddqd + self.kd * (dqd - dq) + self.kp * (qd - q)
        return inverse_dynamics_kernel(self.nominal.kernels, self.nominal.theta, q, dq, v), np.zeros(0)

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(kp=self.kp.tolist(), kd=self.kd.tolist(), nominal=self.nominal.theta_dict())
        return out
