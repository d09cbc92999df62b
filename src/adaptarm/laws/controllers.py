"""Controller objects: validated gains around the pure laws of :mod:`adaptarm.laws.kernels`.

Every controller threads its state explicitly (diffrax style)::

    x0 = ctrl.init()
    tau, dx = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)   # pure: no hidden state changes
    x1, hits = ctrl.advance(x, dx, h)                    # sampled-data update, bounds enforced

``evaluate`` is safe inside an adaptive ODE solver (the continuous mode calls it at every stage);
``advance`` is the discrete update used at the controller's sample instants.

A controller is three things: its gains as a named structure (:meth:`Controller.kernel_parameters`,
a :class:`typing.NamedTuple` declared beside each kind: :class:`SACGains`, :class:`BACGains`,
:class:`PACGains`, :class:`PDGains`, :class:`PlaybackParameters`), its state as named groups
(:meth:`Controller.state_layout`), and two pure kernels, ``law_kernel(params, x, e, de, yd) -> (tau,
dx)`` and ``advance_kernel(params, x, dx, h, n_bounded) -> (x_next, hits)``, which read the gains by
name (``params.sac.mu``, ``params.delta_min``).  A kind that extends another composes its gains (BAC's
and PAC's hold SAC's as the field ``sac``).  ``evaluate`` and ``advance`` only call the kernels, so the
compiled engine can call the same ones (README, *Writing your own controller*); numba compiles and
caches functions of NamedTuples, so the fields must keep their types: floats as Python floats, arrays
as float64 C-contiguous.
"""

from __future__ import annotations

import warnings
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_diagonal, as_positive_scalar, as_vector, check_bounds, check_model, check_within
from ..errors import GainConditionWarning, ParameterError
from ..models.base import KernelModel, inverse_dynamics_kernel
from . import kernels as K

UpdateSign = Literal["proof", "as_printed"]


# -- kernel parameters, one structure per kind (read by name in adaptarm.laws.kernels) ---------------


class SACGains(NamedTuple):
    """The desired-compensation gains every adaptive law shares ((3.3), (3.16)-(3.18)): diagonals of
    ``mu``, ``Kr`` and ``Gamma``, the damping gain ``kn`` and the bounding function ``rho = rho0 + rho1
    ||e||``."""

    mu: FloatArray
    kr: FloatArray
    kn: float
    rho0: float
    rho1: float
    gamma_phi: FloatArray


class BACGains(NamedTuple):
    """BAC's gains: SAC's, then the effectiveness update (3.33): its learning rates, bounds and sign."""

    sac: SACGains
    gamma_delta: FloatArray
    delta_min: FloatArray
    delta_max: FloatArray
    sign: float


class PACGains(NamedTuple):
    """PAC's gains: SAC's, then the effectiveness update (3.34): its learning rates, bounds, the
    projection's boundary layer ``epsilon`` and the sign."""

    sac: SACGains
    gamma_delta: FloatArray
    delta_min: FloatArray
    delta_max: FloatArray
    epsilon: float
    sign: float


class PDGains(NamedTuple):
    """The PD baseline's diagonal gains."""

    kp: FloatArray
    kd: FloatArray


class PlaybackParameters(NamedTuple):
    """:class:`Playback`'s torque table, one row per sample."""

    torque: FloatArray


def _array(value: Any) -> FloatArray:
    """A kernel parameter array: float64, C-contiguous (so numba's type of the structure is stable)."""
    return np.ascontiguousarray(value, dtype=np.float64)


def gain_condition_margin(kr: ArrayLike, mu: ArrayLike, kn: float) -> float:
    """Margin of the sufficient condition (3.37): ``min(lmin(Kr), lmin(mu)) - 1/(4 kn)``.

    Positive means the condition holds; the value is the constant ``kappa`` of (3.44).

    Examples
    --------
    >>> round(gain_condition_margin([0.55, 0.6], [1.5, 1.5], 0.5), 6)
    0.05
    """
    return float(min(np.min(kr), np.min(mu)) - 1.0 / (4.0 * kn))


class Controller:
    """Base class: a feedback law ``tau = k(x, t, q, dq, reference)`` with state ``x``.

    Subclasses set ``law_kernel`` (and ``advance_kernel`` if forward Euler is not the update) to
    module-level :func:`~adaptarm._kernel.kernel` functions and implement :meth:`kernel_parameters`
    and :meth:`state_layout`; or, for a law without a kernel, override :meth:`evaluate` (it then runs
    on the Python engine only).
    """

    name: str = "controller"
    law_kernel: Any = None
    advance_kernel: Any = staticmethod(K.euler_advance)

    def __init__(self, model: KernelModel, mu: ArrayLike) -> None:
        check_model("model", model)
        self.model = model
        self.n_joints = model.n_joints
        self.mu = as_diagonal("mu", mu, self.n_joints)

    # -- state layout -------------------------------------------------------------------------
    n_phi: int = 0
    n_delta: int = 0

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        """The state's named groups in order, ``((name, size), ...)``; ``phi_hat`` and the effectiveness
        group (``delta_hat``, or BAC's ``delta_log_odds``) as the laws of this module use them."""
        return ()

    # state groups that are coordinates rather than physical quantities (BAC's log-odds, which grow
    # without limit as the estimate nears its bound): a run checks them for finiteness only
    coordinate_groups: tuple[str, ...] = ()

    def state_bounds(self, bound: float) -> FloatArray:
        """Per state entry, the largest ``|x_i|`` a run allows before it calls the run diverged: ``bound``,
        or ``inf`` for the entries of :attr:`coordinate_groups` (checked for finiteness only)."""
        return np.concatenate([np.full(size, np.inf if group in self.coordinate_groups else float(bound))
                               for group, size in self.state_layout()] or [np.zeros(0)])

    @property
    def n_state(self) -> int:
        return int(sum(size for _, size in self.state_layout()))

    def init(self) -> FloatArray:
        """Initial controller state."""
        return np.zeros(self.n_state)

    def kernel_parameters(self) -> Any:
        """The gains as ``law_kernel`` and ``advance_kernel`` take them: the kind's NamedTuple (a user
        kind may return a plain tuple that its own kernels unpack), its floats Python floats and its
        arrays float64 C-contiguous."""
        raise NotImplementedError(f"{type(self).__name__} has no kernel parameters")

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
        """Named state groups recorded beside ``phi_hat`` and ``delta_hat`` (batch of states in, arrays
        out): every group of :meth:`state_layout` other than those two."""
        x = np.asarray(x)
        out, start = {}, 0
        for group, size in self.state_layout():
            if group not in ("phi_hat", "delta_hat"):
                out[group] = x[..., start : start + size]
            start += size
        return out

    # -- laws ---------------------------------------------------------------------------------
    def evaluate(
        self, x: FloatArray, t: float, q: FloatArray, dq: FloatArray,
        qd: FloatArray, dqd: FloatArray, ddqd: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Commanded torque and state derivative (pure): ``law_kernel`` with the regressor of the
        controller's model at the desired trajectory."""
        if self.law_kernel is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither law_kernel nor evaluate()")
        yd = self.model.kernels.regressor(self.model.theta, qd, dqd, ddqd)
        return self.law_kernel(self.kernel_parameters(), x, qd - q, dqd - dq, yd)

    def advance(self, x: FloatArray, dx: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        """State after one sample period ``h``; returns ``(x_next, bound_hits)``."""
        return self.advance_kernel(self.kernel_parameters(), x, dx, h, self.n_delta)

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

    law_kernel = staticmethod(K.sac_law)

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
    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return (("phi_hat", self.n_phi),)

    def kernel_parameters(self) -> SACGains:
        return SACGains(mu=_array(self.mu), kr=_array(self.kr), kn=float(self.kn), rho0=float(self.rho0),
                        rho1=float(self.rho1), gamma_phi=_array(self.gamma_phi))

    def init(self) -> FloatArray:
        return self.phi_hat0.copy()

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

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return (("phi_hat", self.n_phi), ("delta_hat", self.n_delta))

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
    law_kernel = staticmethod(K.bac_law)

    def _check_initial_estimate(self, d0: FloatArray) -> None:
        check_within("delta_hat0", d0, self.lower, self.upper, strict=True)

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return (("phi_hat", self.n_phi), ("delta_log_odds", self.n_delta))

    # the estimate dmin + W sigmoid(l) stays inside its bounds whatever l: |l| is not a physical size
    coordinate_groups = ("delta_log_odds",)

    def kernel_parameters(self) -> BACGains:
        return BACGains(sac=super().kernel_parameters(), gamma_delta=_array(self.gamma_delta),
                        delta_min=_array(self.lower), delta_max=_array(self.upper), sign=float(self.sign))

    def init(self) -> FloatArray:
        return np.concatenate([self.phi_hat0, K.log_odds_of_bounded(self.delta_hat0, self.lower, self.upper)])

    def delta_hat(self, x: FloatArray) -> FloatArray:
        return K.bounded_from_log_odds(np.asarray(x)[..., self.n_phi : self.n_phi + self.n_delta], self.lower, self.upper)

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
    law_kernel = staticmethod(K.pac_law)
    advance_kernel = staticmethod(K.pac_advance)

    def __init__(self, model: KernelModel, *, epsilon: float = 0.01, **kwargs: Any) -> None:
        super().__init__(model, **kwargs)
        eps = as_positive_scalar("epsilon", epsilon)
        half = float(np.min(self.upper - self.lower)) / 2.0
        if eps >= half:
            raise ParameterError("epsilon", f"must be in (0, {half:.6g}) (half the narrowest bound interval), got {eps}")
        self.eps = eps

    def kernel_parameters(self) -> PACGains:
        return PACGains(sac=super().kernel_parameters(), gamma_delta=_array(self.gamma_delta),
                        delta_min=_array(self.lower), delta_max=_array(self.upper), epsilon=float(self.eps),
                        sign=float(self.sign))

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
    law_kernel = staticmethod(K.pd_law)

    def __init__(self, model: KernelModel, *, kp: ArrayLike, kd: ArrayLike) -> None:
        check_model("model", model)
        kp_v = as_diagonal("kp", kp, model.n_joints)
        kd_v = as_diagonal("kd", kd, model.n_joints)
        super().__init__(model, kp_v / kd_v)
        self.kp, self.kd = kp_v, kd_v

    def kernel_parameters(self) -> PDGains:
        return PDGains(kp=_array(self.kp), kd=_array(self.kd))

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(kp=self.kp.tolist(), kd=self.kd.tolist())
        return out


class Playback(Controller):
    """Open loop: the torque of a table, one row per sample, whatever the measurement (a log's commanded
    torque fed to a plant, which isolates the plant model's error from the controller's).  Its state
    counts the samples (``k / N`` for a table of ``N`` rows); ``mu`` only labels the recorded filtered error.

    Examples
    --------
    >>> from adaptarm.models import two_link_imi
    >>> law = Playback(two_link_imi(), [[1.0, 2.0], [3.0, 4.0]])
    >>> tau, _ = law.evaluate(law.init(), 0.0, *[np.zeros(2)] * 5)
    >>> tau.tolist(), law.advance(law.init(), np.zeros(1), 0.01)[0].tolist()
    ([1.0, 2.0], [0.5])
    """

    name = "playback"
    law_kernel = staticmethod(K.playback_law)
    advance_kernel = staticmethod(K.playback_advance)

    def __init__(self, model: KernelModel, torque: ArrayLike, *, mu: ArrayLike = 1.0) -> None:
        super().__init__(model, mu)
        table = np.ascontiguousarray(np.asarray(torque, dtype=float))
        if table.ndim != 2 or table.shape[1] != self.n_joints or table.shape[0] < 1:
            raise ParameterError("torque", f"must be a (samples, {self.n_joints}) table, got shape {table.shape}")
        if not np.all(np.isfinite(table)):
            raise ParameterError("torque", "has non-finite entries")
        self.torque = table

    def state_layout(self) -> tuple[tuple[str, int], ...]:
        return (("sample", 1),)

    def kernel_parameters(self) -> PlaybackParameters:
        return PlaybackParameters(torque=_array(self.torque))

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(samples=int(self.torque.shape[0]))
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
        check_model("model", model)
        kp_v = as_diagonal("kp", kp, model.n_joints)
        kd_v = as_diagonal("kd", kd, model.n_joints)
        super().__init__(model, kp_v / kd_v)
        self.kp, self.kd = kp_v, kd_v
        if nominal is not None:
            check_model("nominal", nominal)
        self.nominal = model if nominal is None else nominal
        if self.nominal.n_joints != model.n_joints:
            raise ParameterError("nominal", f"must have {model.n_joints} joints, got {self.nominal.n_joints}")

    def kernel_parameters(self) -> tuple[Any, ...]:
        return ()  # no state to advance; the law itself needs the nominal model's dynamics (Python only)

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):  # type: ignore[override]
        v = ddqd + self.kd * (dqd - dq) + self.kp * (qd - q)
        return inverse_dynamics_kernel(self.nominal.kernels, self.nominal.theta, q, dq, v), np.zeros(0)

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update(kp=self.kp.tolist(), kd=self.kd.tolist(), nominal=self.nominal.theta_dict())
        return out
