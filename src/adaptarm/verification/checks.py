"""Verification checks: each compares two independent computations and reports a margin.

``adaptarm verify SCENARIO`` runs :func:`run_verification`; the test-suite asserts the same
properties (and more) directly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..actuators.chain import Actuation
from ..analysis.lyapunov import expected_residual, lyapunov_rate_closed_form
from ..errors import SimulationDiverged
from ..laws.controllers import BAC, PAC, AdaptiveController, _EffectivenessEstimating
from ..laws.kernels import projection
from ..models.base import KernelModel
from ..scenarios.base import Scenario, Setup
from ..simulation.options import SimulationOptions
from ..simulation.simulator import simulate
from ..trajectories.trajectories import Trajectory


@dataclass(frozen=True)
class Check:
    """One verification result: ``passed`` means ``value`` is within ``tolerance`` (see ``detail``)."""

    name: str
    passed: bool
    value: float
    tolerance: float
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _random_states(model: KernelModel, rng: np.random.Generator, count: int) -> list[tuple[FloatArray, ...]]:
    n = model.n_joints
    return [
        (rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)) for _ in range(count)
    ]


def model_checks(model: KernelModel, rng: np.random.Generator, count: int = 100) -> list[Check]:
    """SPD inertia, skew symmetry of dM/dt - 2C, regressor identity, forward/inverse dynamics."""
    states = _random_states(model, rng, count)
    rigid = model.rigid_body()  # the regressor is exact without the entries it does not cover
    min_eig, asym, skew, reg, inv = np.inf, 0.0, 0.0, 0.0, 0.0
    h = 1e-6
    for q, dq, ddq in states:
        m = model.inertia(q)
        asym = max(asym, float(np.max(np.abs(m - m.T))))
        min_eig = min(min_eig, float(np.min(np.linalg.eigvalsh(0.5 * (m + m.T)))))
        # dM/dt along the motion by central differences, independent of C.
        m_dot = (model.inertia(q + h * dq) - model.inertia(q - h * dq)) / (2 * h)
        s = m_dot - 2 * model.coriolis(q, dq)
        skew = max(skew, float(np.max(np.abs(s + s.T))) / max(1.0, float(np.max(np.abs(m_dot)))))
        tau = rigid.inertia(q) @ ddq + rigid.coriolis(q, dq) @ dq + rigid.gravity(q) + rigid.friction(dq)
        y_phi = rigid.regressor(q, dq, ddq) @ rigid.parameters
        reg = max(reg, float(np.max(np.abs(y_phi - tau))) / max(1.0, float(np.max(np.abs(tau)))))
        inv = max(inv, float(np.max(np.abs(model.forward_dynamics(q, dq, model.inverse_dynamics(q, dq, ddq)) - ddq))))
    return [
        Check("inertia_symmetric", asym <= 1e-12, asym, 1e-12, "max |M - M^T|"),
        Check("inertia_positive_definite", min_eig > 0, min_eig, 0.0, "min eigenvalue of M(q) over random q (> 0)"),
        Check("skew_symmetry", skew <= 1e-6, skew, 1e-6, "max |S + S^T|, S = dM/dt (finite diff.) - 2C, relative"),
        Check("regressor_identity", reg <= 1e-12, reg, 1e-12,
              "max |Y phi - (M ddq + C dq + G + F)|, relative"
              + (f" (with {', '.join(model.regressor_excludes)} = 0)" if model.regressor_excludes else "")),
        Check("forward_inverse_dynamics", inv <= 1e-9, inv, 1e-9, "max |FD(ID(ddq)) - ddq|"),
    ]


def trajectory_check(traj: Trajectory, t_final: float, rng: np.random.Generator) -> Check:
    """Analytic derivatives of the desired trajectory against central differences."""
    h = 1e-5
    worst = 0.0
    for t in rng.uniform(h, t_final, 100):
        q, dq, ddq = traj.evaluate(t)
        qp, dqp, _ = traj.evaluate(t + h)
        qm, dqm, _ = traj.evaluate(t - h)
        worst = max(worst, float(np.max(np.abs((qp - qm) / (2 * h) - dq))), float(np.max(np.abs((dqp - dqm) / (2 * h) - ddq))))
    return Check("trajectory_derivatives", worst <= 1e-6, worst, 1e-6, "max |central difference - analytic|")


def projection_check(ctrl: _EffectivenessEstimating, rng: np.random.Generator, count: int = 2000) -> Check:
    """Property (3.35), ``(theta - theta*)^T (Proj(theta, y) - y) <= 0``, on random samples."""
    lo, hi = ctrl.lower, ctrl.upper
    eps = ctrl.eps if isinstance(ctrl, PAC) else 0.01 * float(np.min(hi - lo))
    worst = -np.inf
    for _ in range(count):
        theta = rng.uniform(lo, hi)
        star = rng.uniform(lo + eps, hi - eps)
        y = rng.normal(0, 10, lo.shape[0])
        worst = max(worst, float((theta - star) @ (projection(theta, y, lo, hi, eps) - y)))
    return Check("projection_property", worst <= 1e-12, worst, 1e-12, "max (theta - theta*)^T (Proj(theta, y) - y) (<= 0)")


def gain_check(ctrl: AdaptiveController) -> Check:
    return Check("gain_condition", ctrl.gain_margin > 0, ctrl.gain_margin, 0.0, "min(lmin(Kr), lmin(mu)) - 1/(4 kn) (> 0)")


def lyapunov_check(setup: Setup, horizon: float, points: int = 150) -> Check:
    """Numerical dV/dt along a tight continuous run against the closed form of the proofs.

    BAC: identity (3.42) up to the predicted residual; PAC: inequality (3.47); SAC: identity with the
    residual ``-sum delta r tau`` of the ignored effectiveness.
    """
    model, ctrl, traj, lam = setup.model, setup.controller, setup.trajectory, setup.effectiveness
    assert isinstance(ctrl, AdaptiveController)
    opts = SimulationOptions(t_final=horizon, mode="continuous", method="DOP853", rtol=1e-11, atol=1e-12, record_dt=horizon / 100)
    res = simulate(model, ctrl, traj, lam, setup.q0, setup.dq0, opts)
    n = model.n_joints
    phi = model.parameters

    def lyap(t: float) -> float:
        y = res.dense(t)
        q, dq, x = y[:n], y[n : 2 * n], y[2 * n :]
        qd, dqd, _ = traj.evaluate(t)
        e = qd - q
        r = ctrl.filtered_error(e, dqd - dq)
        return ctrl.lyapunov(x, model.inertia(q), e, r, phi, lam.delta(t))

    h = 1e-4
    worst, scale, used = 0.0, 0.0, 0
    width = getattr(ctrl, "upper", np.ones(n)) - getattr(ctrl, "lower", np.zeros(n))
    for t in np.linspace(0.05 * horizon, 0.95 * horizon, points):
        y = res.dense(t)
        q, dq, x = y[:n], y[n : 2 * n], y[2 * n :]
        if isinstance(ctrl, BAC):
            # V1's log terms are ill-conditioned next to a bound (the estimate can sit within 1e-12
            # of it): such instants test the solver's rounding, not the identity.
            gap = np.minimum(ctrl.delta_hat(x) - ctrl.lower, ctrl.upper - ctrl.delta_hat(x)) / width
            if np.min(gap) < 1e-3:
                continue
        qd, dqd, ddqd = traj.evaluate(t)
        v_num = (lyap(t + h) - lyap(t - h)) / (2 * h)
        if not np.isfinite(v_num):
            continue
        closed = lyapunov_rate_closed_form(model, ctrl, q, dq, qd, dqd, ddqd)
        tau, _ = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        r = ctrl.filtered_error(qd - q, dqd - dq)
        resid = expected_residual(ctrl, r, tau, ctrl.delta_hat(x), lam.delta(t))
        scale = max(scale, abs(closed), abs(v_num))
        used += 1
        if resid is None:  # PAC: dV/dt <= closed form
            worst = max(worst, v_num - closed)
        else:
            worst = max(worst, abs(v_num - closed - resid))
    rel = worst / max(scale, 1e-300)
    kind = "inequality (3.47)" if isinstance(ctrl, PAC) else "identity (3.42)"
    kind += ", ideal actuator"
    ok = rel <= 1e-5 and used >= 10
    return Check(
        f"lyapunov_{ctrl.name}", ok, rel, 1e-5,
        f"numerical dV/dt vs closed form, {kind}, relative to max |dV/dt|, {used} of {points} instants",
    )


def bounds_check(setup: Setup, horizon: float) -> Check:
    """The sampled-data estimate stays inside its bounds along a run."""
    ctrl = setup.controller
    assert isinstance(ctrl, _EffectivenessEstimating)
    res = simulate(setup.model, ctrl, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0,
                   setup.options.model_copy(update={"t_final": horizon, "mode": "sampled"}),
                   sensor=setup.sensor, limits=setup.limits)
    below = float(np.max(ctrl.lower - res.delta_hat))
    above = float(np.max(res.delta_hat - ctrl.upper))
    worst = max(below, above)
    strict = isinstance(ctrl, BAC)
    ok = worst < 0 if strict else worst <= 0
    return Check("estimate_within_bounds", ok, worst, 0.0,
                 f"max excursion beyond [delta_min, delta_max] (sampled run, {sum(res.bound_enforcements)} bound enforcements)")


def ideal_plant(setup: Setup) -> Setup:
    """The same setup with the ideal actuator (Lambda tau exactly), exact sensing and no joint limits."""
    lam = setup.effectiveness.effectiveness if isinstance(setup.effectiveness, Actuation) else setup.effectiveness
    return replace(setup, effectiveness=lam, sensor=None, limits=None)


def sampled_continuous_check(setup: Setup, horizon: float, factors: tuple[int, int] = (2, 8)) -> Check:
    """Sampled-data runs at 2 and 8 times the scenario rate approach the continuous run (ideal actuator)."""
    setup = ideal_plant(setup)
    base = setup.options.model_copy(update={"t_final": horizon})
    args = (setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0)
    grid = 1.0 / (base.rate_hz * factors[0])
    cont = simulate(*args, base.model_copy(update={"mode": "continuous", "rtol": 1e-10, "atol": 1e-12, "record_dt": grid}))
    errs = []
    for factor in factors:
        samp = simulate(*args, base.model_copy(update={"mode": "sampled", "rate_hz": base.rate_hz * factor}))
        step = factor // factors[0]  # the faster grid refines the continuous run's grid
        errs.append(float(np.max(np.abs(samp.q[::step] - cont.q))))
    ratio = errs[0] / max(errs[1], 1e-300)
    want = 0.5 * factors[1] / factors[0]  # first order in the period: ideally factors[1] / factors[0]
    return Check("sampled_converges_to_continuous", ratio > want, ratio, want,
                 f"max |q_sampled - q_continuous| at {factors[0]}x / {factors[1]}x the rate = {errs[0]:.3g} / {errs[1]:.3g}, ideal actuator")


def run_verification(
    scenario: Scenario, settings: Any, controller: str, *, seed: int = 0, horizon: float = 5.0
) -> list[Check]:
    """All checks that apply to ``controller`` on ``scenario``; run-based checks use ``horizon`` seconds."""
    rng = np.random.default_rng(seed)
    setup = scenario.build(settings, controller)
    horizon = min(horizon, setup.options.t_final)
    checks = model_checks(setup.model, rng)
    checks.append(trajectory_check(setup.trajectory, setup.options.t_final, rng))
    ctrl = setup.controller
    run_based: list[tuple[str, Any]] = []
    if isinstance(ctrl, AdaptiveController):
        checks.append(gain_check(ctrl))
        if isinstance(ctrl, _EffectivenessEstimating):
            checks.append(projection_check(ctrl, rng))
            run_based.append(("estimate_within_bounds", lambda: bounds_check(setup, horizon)))
        run_based.append((f"lyapunov_{ctrl.name}", lambda: lyapunov_check(ideal_plant(setup), horizon)))
    run_based.append(("sampled_converges_to_continuous", lambda: sampled_continuous_check(setup, horizon)))
    for name, make in run_based:
        try:
            checks.append(make())
        except SimulationDiverged as exc:  # a diverging law fails its check; the others still run
            checks.append(Check(name, False, float("nan"), float("nan"), str(exc)))
    return checks
