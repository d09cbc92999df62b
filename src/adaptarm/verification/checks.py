"""Verification checks: each compares two independent computations and reports a margin.

``adaptarm verify SCENARIO`` runs :func:`run_verification`; the test-suite asserts the same
properties (and more) directly.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from .._validation import FloatArray
from ..actuators.chain import Actuation
from ..analysis.lyapunov import auxiliary_term, lyapunov_rate_closed_form, projection_reference, residual_terms
from ..errors import ParameterError, SimulationDiverged
from ..laws.controllers import BAC, PAC, AdaptiveController, _EffectivenessEstimating
from ..laws.kernels import projection
from ..models.base import KernelModel
from ..models.identifiable import parameters_in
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


@dataclass
class _LyapunovSamples:
    """dV/dt by central differences and the analysis's closed forms at instants of a tight run."""

    t: FloatArray
    v: FloatArray  # V itself
    v_num: FloatArray
    closed: FloatArray
    terms: dict[str, FloatArray]
    active: FloatArray  # PAC: 1 where the projection acts at that instant
    x_norm: FloatArray  # ||X|| of (3.28)
    z_norm: FloatArray  # ||z||, z = [e; r]
    rho: FloatArray  # the bound rho(||e||) the controller uses
    excursion: float  # largest distance of the estimate beyond [delta_min, delta_max] (0 if inside)
    horizon: float
    diverged: str | None
    points: int
    left_bounds_at: float | None  # first recorded time the estimate is outside [delta_min, delta_max]


def _lyapunov_samples(setup: Setup, horizon: float, points: int) -> _LyapunovSamples:
    model, ctrl, traj, lam = setup.model, setup.controller, setup.trajectory, setup.effectiveness
    assert isinstance(ctrl, AdaptiveController)
    diverged = None

    def tight(t_end: float) -> Any:
        opts = SimulationOptions(t_final=t_end, mode="continuous", method="DOP853", rtol=1e-11, atol=1e-12,
                                 record_dt=t_end / 100, rate_hz=max(1000.0, 10.0 / t_end),  # (rate: unused here)
                                 engine=setup.options.engine)  # the engine the settings ask for
        return simulate(model, ctrl, traj, lam, setup.q0, setup.dq0, opts)

    try:
        res = tight(horizon)
    except SimulationDiverged as exc:  # judge the law on the part of the run before it diverged
        diverged = str(exc)
        if not exc.time > 0.0:
            raise
        horizon = 0.9 * exc.time
        res = tight(horizon)
    n = model.n_joints
    phi = parameters_in(ctrl.model, model)
    left_at, excursion = None, 0.0
    if isinstance(ctrl, _EffectivenessEstimating):
        # slack for the solver's own error (~1e-10 here); a law that guards the wrong side goes far past it
        slack = 1e-4 * (ctrl.upper - ctrl.lower)
        beyond = np.maximum(ctrl.lower - res.delta_hat, res.delta_hat - ctrl.upper)
        outside = np.any(beyond > slack, axis=1)
        left_at = float(res.t[np.argmax(outside)]) if outside.any() else None
        excursion = float(max(np.max(beyond), 0.0))

    def lyap(t: float) -> float:
        y = res.dense(t)
        q, dq, x = y[:n], y[n : 2 * n], y[2 * n :]
        qd, dqd, _ = traj.evaluate(t)
        e = qd - q
        return ctrl.lyapunov(x, model.inertia(q), e, ctrl.filtered_error(e, dqd - dq), phi, lam.delta(t))

    h = 2e-5  # V' is continuous but not smooth where the projection switches: keep the difference step short
    rows: list[tuple[float, float, float, dict[str, float], float, float, float, float, float]] = []
    for t in np.linspace(0.05 * horizon, 0.95 * horizon, points):
        y = res.dense(t)
        q, dq, x = y[:n], y[n : 2 * n], y[2 * n :]
        qd, dqd, ddqd = traj.evaluate(t)
        v_num = (lyap(t + h) - lyap(t - h)) / (2 * h)
        v_here = lyap(t)
        if not (np.isfinite(v_num) and np.isfinite(v_here)):
            continue
        closed = lyapunov_rate_closed_form(model, ctrl, q, dq, qd, dqd, ddqd)
        tau, _ = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        r = ctrl.filtered_error(qd - q, dqd - dq)
        dh = ctrl.delta_hat(x)
        active = 0.0
        if isinstance(ctrl, PAC):
            y_dir = -ctrl.sign * tau * r
            active = float(np.any(projection_reference(dh, y_dir, ctrl.lower, ctrl.upper, ctrl.eps) != y_dir))
        e = qd - q
        x_aux = auxiliary_term(model, q, dq, qd, dqd, ddqd, ctrl.mu)
        rows.append((float(t), float(v_num), closed, residual_terms(ctrl, r, tau, dh, lam.delta(t)), active,
                     float(np.linalg.norm(x_aux)), float(np.sqrt(e @ e + r @ r)), float(ctrl.rho(e)), float(v_here)))
    names = list(rows[0][3]) if rows else []
    return _LyapunovSamples(
        t=np.array([r[0] for r in rows]), v=np.array([r[8] for r in rows]), v_num=np.array([r[1] for r in rows]),
        closed=np.array([r[2] for r in rows]),
        terms={k: np.array([r[3][k] for r in rows]) for k in names}, active=np.array([r[4] for r in rows]),
        x_norm=np.array([r[5] for r in rows]), z_norm=np.array([r[6] for r in rows]), rho=np.array([r[7] for r in rows]),
        horizon=horizon, diverged=diverged, points=points, left_bounds_at=left_at, excursion=excursion,
    )


LYAPUNOV_TOLERANCE = 1e-5  # relative to the rate scale below: central differences of a 1e-11-tolerance run
# The rate scale's floor, per unit of V: the central difference (step 2e-5 s) of a V computed to about
# 1e-11 relative carries about 2.5e-7 |V| per second of noise, so a run whose dV/dt stays far below
# |V| per second (a start on the trajectory: nothing moves) is judged against |V| / 1 s, not against
# its own near-zero rate, on which a relative tolerance means nothing
RATE_FLOOR_PER_SECOND = 1.0
# and an absolute floor, in V's units per second (W for a V in J), for a run that stays at V = 0 (on
# the trajectory with exact estimates: V and dV/dt are round-off, 1e-22 and below): with the tolerance,
# dV/dt errors below 1e-12 W pass whatever the run's own scale
RATE_FLOOR_ABSOLUTE = 1e-12 / LYAPUNOV_TOLERANCE


def rate_scale(data: _LyapunovSamples) -> float:
    """What dV/dt errors are measured against: ``max(max |dV/dt|, max |closed form|, max |V| x 1/s,
    1e-7)``, so that the tolerance is relative above the floors and absolute (1e-12) below them."""
    return max(float(np.max(np.abs(data.closed))), float(np.max(np.abs(data.v_num))),
               RATE_FLOOR_PER_SECOND * float(np.max(np.abs(data.v))), RATE_FLOOR_ABSOLUTE)
MIN_INSTANTS = 10


def lyapunov_checks(setup: Setup, horizon: float, points: int = 150) -> list[Check]:
    """Four questions about the Lyapunov analysis, answered on one tight continuous run (ideal actuator).

    ``lyapunov_identity_<ctrl>``: *does the simulation match the analysis?*  The numerical dV/dt
    equals the closed form (3.42) plus the residual that the analysis predicts for the configured law
    (:func:`~adaptarm.analysis.lyapunov.residual_terms`).

    The proof's conclusion, dV/dt <= -kappa ||z||^2 (3.44), rests on three steps, each its own check:

    ``lyapunov_proof_<ctrl>``: the update law does its part: dV/dt equals (BAC, SAC) or stays below
    (PAC) the closed form (3.42) / (3.47) with no residual, and the estimate stays inside its bounds.
    With the printed update signs, or SAC under a deficiency, this fails and the detail names the term
    that breaks it.  For PAC the inequality is only tested where the projection's remainder is not
    negligible, so a run where it never is fails as vacuous.

    ``bounding_function_3_29``: the premise ``||X|| <= rho ||z||`` (3.29) with the controller's rho,
    which turns (3.42) into (3.43); it depends on rho and on how far the run strays, not on the law.

    ``lyapunov_decrease_3_44``: the conclusion itself, ``dV/dt <= -kappa ||z||^2`` with kappa the gain
    margin of (3.37).

    A run too short to judge (fewer than 10 usable instants) fails every one of them.
    """
    ctrl = setup.controller
    assert isinstance(ctrl, AdaptiveController)
    name = ctrl.name
    law = "(3.47), ideal actuator" if isinstance(ctrl, PAC) else "(3.42), ideal actuator"
    names = (f"lyapunov_identity_{name}", f"lyapunov_proof_{name}", "bounding_function_3_29", "lyapunov_decrease_3_44")
    data = _lyapunov_samples(setup, horizon, points)
    used = data.t.size
    span = f"{used} of {data.points} instants on [0, {data.horizon:.3g}] s"
    if data.diverged:
        span += f"; the full run diverged ({data.diverged})"
    if used < MIN_INSTANTS:
        msg = f"vacuous: only {span} usable (need {MIN_INSTANTS})"
        return [Check(n, False, float("nan"), LYAPUNOV_TOLERANCE, msg) for n in names]
    scale = rate_scale(data)
    predicted = sum(data.terms.values()) if data.terms else np.zeros(used)
    identity = float(np.max(np.abs(data.v_num - data.closed - predicted))) / scale
    checks = [Check(
        names[0], identity <= LYAPUNOV_TOLERANCE, identity, LYAPUNOV_TOLERANCE,
        f"simulation vs analysis: max |dV/dt - closed form {law} - predicted residual| / rate scale "
        f"{scale:.3g} (max of |dV/dt|, V / 1 s and 1e-7), {span}",
    )]
    gap = (data.v_num - data.closed) / scale
    worst_up = float(np.max(gap))
    if isinstance(ctrl, PAC):
        worst = worst_up
        ok = worst <= LYAPUNOV_TOLERANCE
        remainder = np.abs(predicted) / scale
        n_active = int(np.sum((data.active > 0) & (remainder > LYAPUNOV_TOLERANCE)))
        detail = (f"proof: max (dV/dt - closed form {law}) / rate scale (<= 0), projection remainder above "
                  f"tolerance at {n_active} instants, {span}")
        if data.left_bounds_at is None and not data.diverged and n_active == 0:
            ok = False
            detail = (f"vacuous: the projection's remainder never exceeded the tolerance in {span}, so the "
                      "inequality (3.47) was not tested (lengthen --horizon)")
    else:
        worst = float(np.max(np.abs(gap)))
        ok = worst <= LYAPUNOV_TOLERANCE
        detail = f"proof: max |dV/dt - closed form {law}| / rate scale (= 0), {span}"
    if data.left_bounds_at is not None:
        ok = False
        worst = data.excursion
        detail = (f"proof premise broken: the estimate left [delta_min, delta_max] at t = {data.left_bounds_at:.3g} s "
                  f"(by up to {data.excursion:.3g}; value = that excursion), and (3.35), which the proof uses, holds only inside"
                  + (" (the printed (3.34) projects tau r, the opposite of the update direction -tau r, so the "
                     "projection guards the wrong side)" if getattr(ctrl, "update_sign", "proof") == "as_printed" else "")
                  + f"; {span}")
    if data.diverged:
        ok = False
    if not ok and data.terms and np.max(np.abs(gap)) > LYAPUNOV_TOLERANCE:
        # name the instant where dV/dt exceeds the closed form most: that is what breaks V' <= (3.42)
        k = int(np.argmax(gap)) if worst_up > LYAPUNOV_TOLERANCE else int(np.argmax(np.abs(gap)))
        term, values = max(data.terms.items(), key=lambda kv: abs(kv[1][k]))
        match = float(np.max(np.abs(data.v_num - data.closed - values))) / scale
        detail += (f"; broken by the term {term} = {values[k]:.3g} at t = {data.t[k]:.3g} s "
                   f"(dV/dt - closed form equals it to {match:.1e} relative)")
    checks.append(Check(names[1], ok, worst, LYAPUNOV_TOLERANCE, detail))

    # (3.29): ||X|| <= rho ||z||; the value is the largest ratio ||X|| / (rho ||z||) (<= 1 passes)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(data.z_norm > 0, data.x_norm / (data.rho * data.z_norm), np.where(data.x_norm > 0, np.inf, 0.0))
    k = int(np.argmax(ratio))
    worst_ratio = float(ratio[k])
    over = int(np.sum(ratio > 1.0 + 1e-9))
    detail = (f"max ||X|| / (rho ||z||) (<= 1): ||X|| / ||z|| = {data.x_norm[k] / max(data.z_norm[k], 1e-300):.3g} against "
              f"rho = {data.rho[k]:.3g} at t = {data.t[k]:.3g} s; above at {over} of {used} instants")
    if over:
        detail += "; (3.29) fails, so (3.43)-(3.44) do not follow from (3.42)"
        theta = setup.model.theta_dict()
        excluded = tuple(k for k in getattr(setup.model, "regressor_excludes", ()) or () if theta.get(k, 0.0) != 0.0)
        if excluded:  # X keeps the plant's terms outside the regressor, which do not vanish with z
            detail += (f": the plant has terms outside the controller's regressor ({', '.join(excluded)}), so X does not "
                       "vanish with z and no rho bounds it")
        else:
            detail += ": raise rho (or zeta) or keep the errors smaller"
    checks.append(Check(names[2], over == 0, worst_ratio, 1.0, detail))

    # (3.44): dV/dt <= -kappa ||z||^2
    kappa = ctrl.gain_margin
    excess = (data.v_num + kappa * data.z_norm**2) / scale
    k = int(np.argmax(excess))
    positive = int(np.sum(data.v_num > LYAPUNOV_TOLERANCE * scale))
    worst_excess = float(excess[k])
    ok = worst_excess <= LYAPUNOV_TOLERANCE and kappa > 0
    detail = (f"max (dV/dt + kappa ||z||^2) / rate scale (<= 0), kappa = {kappa:.3g}: worst at t = {data.t[k]:.3g} s; "
              f"dV/dt > 0 at {positive} of {used} instants")
    if not ok:
        blame = [f"(3.37) (kappa = {kappa:.3g} <= 0)"] if kappa <= 0 else []
        if over:
            blame.append("(3.29)")
        if not checks[1].passed:
            blame.append(f"the law's residual ({names[1]})")
        detail += "; broken through " + (", ".join(blame) if blame else "no premise checked here (see the values)")
    checks.append(Check(names[3], ok, worst_excess, LYAPUNOV_TOLERANCE, detail))
    return checks


def proof_assumption_check(setup: Setup, horizon: float) -> Check:
    """The true effectiveness satisfies what the proof assumes, over the horizon.

    BAC: ``delta_min < delta < delta_max``; PAC: ``delta`` in the shrunk box ``[delta_min + epsilon,
    delta_max - epsilon]`` (3.35); both: ``delta`` constant (the proofs use ``d(dtilde)/dt =
    -d(delta_hat)/dt``).  SAC: ``delta(t) = 0`` (its standard proof has Lambda = I).  The value is the
    largest violation (<= 0 passes; the box edges allow a few units in the last place, since a true
    delta exactly on the edge of the shrunk box is inside it).
    """
    ctrl = setup.controller
    lam = setup.effectiveness.effectiveness if isinstance(setup.effectiveness, Actuation) else setup.effectiveness
    t = np.linspace(0.0, horizon, 2001)
    delta = lam.delta_many(t)
    span = f"on [0, {horizon:.3g}] s"
    if isinstance(ctrl, _EffectivenessEstimating):
        eps = ctrl.eps if isinstance(ctrl, PAC) else 0.0
        lo, hi = ctrl.lower + eps, ctrl.upper - eps
        ulps = 4.0 * np.spacing(np.maximum(np.abs(lo), np.abs(hi)))
        worst = float(np.max(np.maximum(lo - delta, delta - hi)))
        strict = isinstance(ctrl, BAC)
        ok = worst < 0 if strict else bool(np.all(np.maximum(lo - delta, delta - hi) <= ulps))
        what = "open interval (delta_min, delta_max)" if strict else "shrunk box [delta_min + epsilon, delta_max - epsilon]"
        detail = f"max excursion of the true delta(t) beyond the {what} {span}"
        drift = float(np.max(np.abs(delta - delta[0])))
        if drift > 0.0:
            ok = False
            worst = max(worst, drift)
            detail += f"; delta(t) is not constant (changes by {drift:.3g}), which the proof assumes"
        return Check("effectiveness_within_proof_bounds", ok, worst, 0.0, detail)
    worst = float(np.max(np.abs(delta)))
    return Check("effectiveness_within_proof_bounds", worst == 0.0, worst, 0.0,
                 f"max |delta(t)| {span}: SAC's standard proof assumes Lambda = I")


def _scaled_gamma(settings: Any, factor: float) -> Any:
    value = np.asarray(settings.gamma_delta, dtype=float) * factor
    return float(value) if value.ndim == 0 else value.tolist()


NEAR_BOUND = 0.05  # where update_path_check starts the estimate, as a fraction of the bounds' width inside each end


def update_path_check(scenario: Scenario, settings: Any, controller: str, horizon: float) -> Check:
    """Every discrete update path the sampled-data controller can take is taken, and each step is right.

    The run uses the scenario's gains with ``gamma_delta`` raised (x1, x10, ..., x1e6, the first
    that exercises every path within the horizon), the ideal actuator and exact sensing.  Where a
    raised gain makes the sampled loop diverge before every path was taken (``planar3`` at x5: its
    estimate, from the bounds' midpoint, never reaches a bound at x1-x3), the gain is not raised
    further: the gains below it are run again with the estimate starting :data:`NEAR_BOUND` of the
    bounds' width inside the upper end, then the lower end, which takes the bound paths at the
    scenario's own gain (a start whose run diverges is skipped and named).  Each recorded step is
    compared with an independent computation from the recorded ``r``, ``tau`` and state:

    - phi_hat: ``phi_hat_{k+1} - phi_hat_k = h Gamma Yd^T r_k`` (3.18);
    - BAC: the step of delta_hat equals a tight ODE solution of (3.33) *in delta_hat itself* with
      ``r tau`` held (where the estimate is well inside; next to a bound, in log-odds); the run must
      bring the estimate within 1e-6 of a bound (where forward Euler in delta_hat stalls);
    - PAC: ``delta_hat_{k+1} = clip(delta_hat_k + h s gamma Proj(delta_hat_k, -s tau_k r_k))``; the run
      must have the projection acting and the clip enforcing a bound.
    """
    name = "update_paths"
    adaptive = controller in ("bac", "pac")
    factors = 10.0 ** np.arange(7)
    trial: tuple[float, Any, dict[str, float], dict[str, int]] | None = None
    diverged: tuple[float, SimulationDiverged] | None = None
    for factor in factors:
        try:
            trial = (factor, None, *_update_path_trial(scenario, settings, controller, horizon, factor, None))
        except SimulationDiverged as exc:
            diverged = (factor, exc)
            break
        if _all_taken(trial[3]):
            break
    skipped: list[str] = []
    if adaptive and diverged is not None and (trial is None or not _all_taken(trial[3])):
        # the gain cannot be raised further: reach the bounds from a start next to them instead
        ctrl = scenario.build(settings, controller).controller
        assert isinstance(ctrl, _EffectivenessEstimating)
        width = np.asarray(ctrl.upper - ctrl.lower, dtype=float)
        near = {"upper": np.asarray(ctrl.upper) - NEAR_BOUND * width, "lower": np.asarray(ctrl.lower) + NEAR_BOUND * width}
        for factor in factors[factors < diverged[0]]:
            for end, start in near.items():
                try:
                    found = (factor, end, *_update_path_trial(scenario, settings, controller, horizon, factor, start))
                except SimulationDiverged as exc:
                    skipped.append(f"x{factor:g} from next to the {end} bound diverged at t = {exc.time:.3g} s")
                    continue
                trial = found  # none so far took every path
                if _all_taken(found[3]):
                    break
            if trial is not None and _all_taken(trial[3]):
                break
    if trial is None:
        assert diverged is not None
        return Check(name, False, float("nan"), 0.0,
                     f"the update-path run (gamma_delta x{diverged[0]:g}) diverged: {diverged[1]}"
                     + (f"; {'; '.join(skipped)}" if skipped else ""))
    factor, end, errors, counts = trial
    worst = max(errors.values())
    tol = 1e-9
    taken = ", ".join(f"{k}: {v}" for k, v in counts.items())
    started = ""
    if diverged is not None and adaptive:
        started = (f"; gamma_delta x{diverged[0]:g} diverged at t = {diverged[1].time:.3g} s"
                   + (f", so the estimate started {100 * NEAR_BOUND:g} % of its bounds' width inside the {end} bound"
                      if end is not None else "") + (f" ({'; '.join(skipped)})" if skipped else ""))
    detail = (f"max step error vs independent computation ({', '.join(f'{k} {v:.1e}' for k, v in errors.items())}); "
              f"sampled run at gamma_delta x{factor:g}, {horizon:.3g} s" + (f"; {taken}" if taken else "") + started)
    if counts and not _all_taken(counts):
        return Check(name, False, worst, tol, "vacuous: a path was never taken even at gamma_delta "
                     f"x{factors[-1] if diverged is None else factor:g}; " + detail)
    return Check(name, worst <= tol, worst, tol, detail)


def _all_taken(counts: dict[str, int]) -> bool:
    return all(v > 0 for v in counts.values())


def _update_path_trial(scenario: Scenario, settings: Any, controller: str, horizon: float, factor: float,
                       start: FloatArray | None) -> tuple[dict[str, float], dict[str, int]]:
    """One run of :func:`update_path_check`: ``gamma_delta`` times ``factor``, the estimate from ``start``
    (None: the scenario's own); the step errors and the paths' counts.  Raises SimulationDiverged."""
    from ..laws.kernels import bac_rate

    update: dict[str, Any] = {}
    if controller in ("bac", "pac"):
        update["gamma_delta"] = _scaled_gamma(settings, factor)
        if start is not None:
            update["delta_hat0"] = [float(v) for v in start]
    trial = settings.model_copy(update=update) if update else settings
    setup = ideal_plant(scenario.build(trial, controller))
    setup = replace(setup, options=setup.options.model_copy(update={"record_every": 1, "record_dt": None}))
    ctrl = setup.controller
    assert isinstance(ctrl, AdaptiveController)
    opts = setup.options.model_copy(update={"t_final": horizon, "mode": "sampled", "state_bound": 1e9})
    res = simulate(setup.model, ctrl, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0, opts)
    h = float(res.t[1] - res.t[0])
    ddqd = setup.trajectory.evaluate_many(res.t)[2]
    yd = np.array([ctrl.model.regressor(a, b, c) for a, b, c in zip(res.qd, res.dqd, ddqd, strict=True)])
    phi_step = np.diff(res.phi_hat, axis=0) - h * ctrl.gamma_phi * np.einsum("kij,ki->kj", yd[:-1], res.r[:-1])
    errors = {"phi_hat": float(np.max(np.abs(phi_step))) / max(1.0, float(np.max(np.abs(res.phi_hat))))}
    counts: dict[str, int] = {}
    if isinstance(ctrl, BAC):
        l = res.states["delta_log_odds"]
        width = ctrl.upper - ctrl.lower
        c = res.r * res.tau
        near = np.abs(l) > np.log(width / 1e-6)  # within 1e-6 of a bound
        counts["steps within 1e-6 of a bound"] = int(near[:-1].any(axis=1).sum())
        inside = np.nonzero(np.all(np.abs(l[:-1]) < 10.0, axis=1))[0]
        pick = inside[np.linspace(0, inside.size - 1, min(40, inside.size)).astype(int)] if inside.size else inside
        worst = 0.0
        for k in pick:  # (3.33) in delta_hat coordinates, r tau held over the sample
            sol = solve_ivp(lambda _t, d, k=k: bac_rate(d, ctrl.lower, ctrl.upper, ctrl.gamma_delta, res.r[k], res.tau[k], ctrl.sign),  # noqa: B023 - solved at once
                            (0.0, h), res.delta_hat[k], method="DOP853", rtol=1e-12, atol=1e-14)
            worst = max(worst, float(np.max(np.abs(sol.y[:, -1] - res.delta_hat[k + 1]) / width)))
        far = np.nonzero(near[:-1].any(axis=1))[0]
        for k in far[:: max(1, far.size // 200)]:  # next to a bound: exact solution in log-odds, kh = -s gamma W r tau h
            exact = l[k] - ctrl.sign * ctrl.gamma_delta * width * c[k] * h
            worst = max(worst, float(np.max(np.abs(exact - l[k + 1]) / np.maximum(1.0, np.abs(exact)))))
        errors["delta_hat (3.33) step"] = worst
    elif isinstance(ctrl, PAC):
        dh = res.delta_hat
        y = -ctrl.sign * res.tau * res.r
        proj = projection_reference(dh, y, ctrl.lower, ctrl.upper, ctrl.eps)  # not the kernel: no shared bug
        want = np.clip(dh[:-1] + h * ctrl.sign * ctrl.gamma_delta * proj[:-1], ctrl.lower, ctrl.upper)
        errors["delta_hat projection step"] = float(np.max(np.abs(want - dh[1:])))
        counts["samples with the projection acting"] = int(np.any(proj[:-1] != y[:-1], axis=1).sum())
        counts["bound enforcements (clip)"] = int(sum(res.bound_enforcements))
    return errors, counts


def bounds_check(setup: Setup, horizon: float) -> Check:
    """The sampled-data estimate stays inside its bounds along a run.

    PAC: ``delta_min <= delta_hat <= delta_max``.  BAC: its state, the log-odds of the estimate, stays
    finite (strictly inside); the float ``delta_hat`` may show a bound only where its true distance
    ``W e^-|l| / (1 + e^-|l|)`` is below one unit in the last place of that bound (a representation
    check of :func:`~adaptarm.laws.kernels.bounded_from_log_odds`: a naive ``lower + W sigmoid(l)``
    fails it).
    """
    ctrl = setup.controller
    assert isinstance(ctrl, _EffectivenessEstimating)
    res = simulate(setup.model, ctrl, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0,
                   setup.options.model_copy(update={"t_final": horizon, "mode": "sampled"}),
                   sensor=setup.sensor, limits=setup.limits)
    below = float(np.max(ctrl.lower - res.delta_hat))
    above = float(np.max(res.delta_hat - ctrl.upper))
    worst = max(below, above)
    ok = worst <= 0
    detail = f"max excursion beyond [delta_min, delta_max] (sampled run, {sum(res.bound_enforcements)} bound enforcements"
    if isinstance(ctrl, BAC):
        l = res.states["delta_log_odds"]
        width = ctrl.upper - ctrl.lower
        on_bound = (res.delta_hat == ctrl.lower) | (res.delta_hat == ctrl.upper)
        ulp = np.spacing(np.maximum(np.abs(ctrl.lower), np.abs(ctrl.upper)))
        distance = width * np.exp(-np.abs(l)) / (1.0 + np.exp(-np.abs(l)))
        unresolved = bool(np.any(on_bound & (distance >= ulp)))
        ok = ok and bool(np.all(np.isfinite(l))) and not unresolved
        detail += (f"; log-odds state finite: {bool(np.all(np.isfinite(l)))}, max |l| = {float(np.max(np.abs(l))):.3g}, "
                   f"{int(on_bound.any(axis=1).sum())} samples closer to a bound than float resolution")
    return Check("estimate_within_bounds", ok, worst, 0.0, detail + ")")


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
    cont = simulate(*args, base.model_copy(update={"mode": "continuous", "engine": "auto", "rtol": 1e-10, "atol": 1e-12,
                                                   "record_dt": grid}))
    errs = []
    for factor in factors:
        samp = simulate(*args, base.model_copy(update={"mode": "sampled", "rate_hz": base.rate_hz * factor}))
        step = factor // factors[0]  # the faster grid refines the continuous run's grid
        errs.append(float(np.max(np.abs(samp.q[::step] - cont.q))))
    ratio = errs[0] / max(errs[1], 1e-300)
    want = 0.5 * factors[1] / factors[0]  # first order in the period: ideally factors[1] / factors[0]
    return Check("sampled_converges_to_continuous", ratio > want, ratio, want,
                 f"max |q_sampled - q_continuous| at {factors[0]}x / {factors[1]}x the rate = {errs[0]:.3g} / "
                 f"{errs[1]:.3g}, ideal actuator")


def run_verification(
    scenario: Scenario, settings: Any, controller: str, *, seed: int = 0, horizon: float = 5.0
) -> list[Check]:
    """All checks that apply to ``controller`` on ``scenario``; run-based checks use ``horizon`` seconds.

    Two families: checks of the implementation (model identities, trajectory derivatives, the
    projection property, each update path, the simulation against the Lyapunov analysis, sampled
    against continuous) and checks of the stability argument itself for these gains and this
    effectiveness (the gain condition (3.37), the true delta inside the bounds the proof assumes,
    dV/dt against the closed form with no residual).
    """
    rng = np.random.default_rng(seed)
    setup = scenario.build(settings, controller)
    # the run-based checks compare sample by sample: they record every sample whatever the settings say
    setup = replace(setup, options=setup.options.model_copy(update={"record_every": 1, "record_dt": None}))
    horizon = min(horizon, setup.options.t_final)
    period = setup.options.period
    if horizon < 2.0 * period * (1.0 - 1e-9):  # the update-path check compares one recorded step with the next
        raise ParameterError("horizon", f"must span at least two controller periods (2 / rate_hz = {2.0 * period:g} s), "
                                        f"got {horizon:g} s")
    n = setup.model.n_joints
    log.info("verify %s / %s: %d joints, horizon %g s (Ctrl-C stops it; the run-based checks grow with the "
             "joints cubed)", scenario.name, controller, n, horizon)
    with _step("model identities"):
        checks = model_checks(setup.model, rng)
        checks.append(trajectory_check(setup.trajectory, setup.options.t_final, rng))
    ctrl = setup.controller
    run_based: list[tuple[tuple[str, ...], Any, str]] = []
    if isinstance(ctrl, AdaptiveController):
        checks.append(gain_check(ctrl))
        checks.append(proof_assumption_check(setup, horizon))
        if isinstance(ctrl, PAC):  # BAC does not use the projection
            checks.append(projection_check(ctrl, rng))
        if isinstance(ctrl, _EffectivenessEstimating):
            run_based.append((("estimate_within_bounds",), lambda: [bounds_check(setup, horizon)], "estimate bounds"))
        short = min(horizon, max(2.0 * period, period * math.floor(2.0 / period + 1e-9)))  # at most 2 s, whole periods
        run_based.append((("update_paths",), lambda: [update_path_check(scenario, settings, controller, short)],
                          "update paths"))
        run_based.append(((f"lyapunov_identity_{ctrl.name}", f"lyapunov_proof_{ctrl.name}", "bounding_function_3_29",
                           "lyapunov_decrease_3_44"), lambda: lyapunov_checks(ideal_plant(setup), horizon),
                          "Lyapunov analysis (a tight continuous run)"))
    run_based.append((("sampled_converges_to_continuous",), lambda: [sampled_continuous_check(setup, horizon)],
                      "sampled against continuous"))
    for names, make, label in run_based:
        try:
            with _step(label):
                checks.extend(make())
        except SimulationDiverged as exc:  # a diverging law fails its checks; the others still run
            checks.extend(Check(name, False, float("nan"), float("nan"), str(exc)) for name in names)
    return checks


log = logging.getLogger("adaptarm.verify")  # progress, one line a step (the CLI prints it on stderr)


@contextmanager
def _step(what: str) -> Iterator[None]:
    """Say on the ``adaptarm.verify`` logger what verify is doing, and how long it took: a long
    verification (a many-joint arm) shows where it is, and Ctrl-C stops it (exit 130)."""
    started = time.perf_counter()
    log.info("verify: %s ...", what)
    yield
    log.info("verify: %s: %.1f s", what, time.perf_counter() - started)
