"""Closed-loop simulation in sampled-data (default) or continuous mode.

Sampled-data semantics (as on the real arm, and as Drake does it): the plant is continuous; at each
sample instant ``t_k = k h`` the controller reads ``q(t_k), dq(t_k)``, computes ``tau_k`` and the
derivative of its state; ``tau_k`` is held until ``t_{k+1}`` while the plant is integrated by RK4
sub-steps; the controller state then advances by one bounded forward-Euler step.  Nothing stateful is
ever called from inside an integrator stage.

Continuous mode puts the controller and its adaptation inside the ODE (the setting of the proofs)
and uses :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import time as _time
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from .._validation import FloatArray, as_vector
from ..actuators.chain import Actuation, IdealActuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError, SimulationDiverged
from ..laws.controllers import AdaptiveController, Controller
from ..models.base import KernelModel, forward_dynamics_kernel
from ..trajectories.trajectories import Trajectory
from .integrators import rk4_step
from .options import SimulationOptions
from .plant import JointLimits, Sensor
from .result import SimulationResult


def _check_finite_bounded(t: float, name: str, value: FloatArray, bound: float) -> None:
    if not np.all(np.isfinite(value)):
        bad = value[~np.isfinite(value)][0]
        raise SimulationDiverged(t, name, float(bad), bound)
    peak = float(np.max(np.abs(value))) if value.size else 0.0
    if peak > bound:
        raise SimulationDiverged(t, name, peak, bound)


def _plant_rhs(t: float, z: FloatArray, held: FloatArray, model: KernelModel, act: Actuation) -> FloatArray:
    n = model.n_joints
    q, dq = z[:n], z[n:]
    ddq = forward_dynamics_kernel(model.kernels, model.theta, q, dq, act.torque(t, held, dq))
    return np.concatenate((dq, ddq))


def simulate(
    model: KernelModel,
    controller: Controller,
    trajectory: Trajectory,
    effectiveness: Effectiveness | Actuation,
    q0: Any,
    dq0: Any = None,
    options: SimulationOptions | None = None,
    meta: dict[str, Any] | None = None,
    *,
    sensor: Sensor | None = None,
    limits: JointLimits | None = None,
) -> SimulationResult:
    """Simulate the closed loop ``M q'' + C q' + G + F = Lambda(t) tau``.

    Parameters
    ----------
    model : the plant (its true parameters are used for the plant and for the Lyapunov function).
    controller : any :class:`~adaptarm.laws.controllers.Controller` for the same number of joints.
    trajectory : desired trajectory.
    effectiveness : Lambda(t) = I + delta(t) (applied exactly: the ideal actuator), or an
        :class:`~adaptarm.actuators.chain.Actuation` such as the QArm PWM chain.
    q0, dq0 : initial joint positions and velocities (dq0 defaults to rest).
    options : :class:`SimulationOptions` (defaults: sampled-data, 1 kHz, 20 s).
    meta : extra entries stored in ``result.meta``.
    sensor : what the controller measures (default: exact q, dq); sampled mode only.
    limits : mechanical joint stops; sampled mode only.

    Raises
    ------
    SimulationDiverged
        A signal became non-finite or exceeded ``options.state_bound``; the message names time and signal.

    Examples
    --------
    >>> from adaptarm.models import two_link_imi
    >>> from adaptarm.laws import PD
    >>> from adaptarm.actuators import ConstantEffectiveness
    >>> from adaptarm.trajectories import thesis_ch4_trajectory
    >>> arm = two_link_imi()
    >>> res = simulate(arm, PD(arm, kp=400, kd=40), thesis_ch4_trajectory(), ConstantEffectiveness([0, 0]),
    ...                q0=[0, 0], options=SimulationOptions(t_final=2.0))
    >>> res.t.shape, round(res.metrics.max_error_deg[0], 2)
    ((2001,), 0.92)
    """
    opts = options or SimulationOptions()
    n = model.n_joints
    act = effectiveness if isinstance(effectiveness, Actuation) else IdealActuation(effectiveness)
    for name, obj in (("controller", controller), ("trajectory", trajectory), ("effectiveness", act)):
        if obj.n_joints != n:
            raise ParameterError(name, f"has {obj.n_joints} joints, the model has {n}")
    q_init = as_vector("q0", q0, n)
    dq_init = np.zeros(n) if dq0 is None else as_vector("dq0", dq0, n)
    started = _time.perf_counter()
    engine, reason, compiled_from = "python", None, None
    if opts.mode == "continuous" and opts.engine == "compiled":
        raise ParameterError("engine", "'compiled' applies to sampled mode only; continuous mode integrates with "
                                       "scipy's solve_ivp (use engine='auto' or 'python')")
    if opts.mode == "continuous" and (not isinstance(act, IdealActuation) or sensor or limits):
        raise ParameterError("mode", "continuous mode supports only the ideal actuator, exact sensing and no joint limits")
    if opts.mode == "sampled":
        from . import compiled

        reason = "engine='python' requested" if opts.engine == "python" else compiled.supports(controller, trajectory, act, sensor, limits)
        if opts.engine == "compiled" and reason is not None:
            raise ParameterError("engine", f"'compiled' cannot run this simulation: {reason}")
        out, compiled_from = None, None
        if reason is None:
            try:
                out, compiled_from = compiled.run_sampled_compiled(
                    model, controller, trajectory, act, q_init, dq_init, opts, sensor, limits  # type: ignore[arg-type]
                )
                engine = "compiled"
                first = opts.model_copy(update={"t_final": min(opts.t_final, 2.0 * opts.period)})
                python = _run_sampled(model, controller, trajectory, act, q_init, dq_init, first, sensor, limits)
                wrong = compiled.first_samples_mismatch(python, out)
                if wrong is not None:
                    raise compiled.NotCompilable(wrong)
            except compiled.NotCompilable as exc:  # e.g. a user model whose kernels are plain Python
                if opts.engine == "compiled":
                    raise ParameterError("engine", f"'compiled' cannot run this simulation: {exc}") from None
                reason, out, engine, compiled_from = str(exc), None, "python", None
        if out is None:
            out = _run_sampled(model, controller, trajectory, act, q_init, dq_init, opts, sensor, limits)
        t, z, x, tau, held, applied, flags, stops, hits = out
        dense = None
    else:
        t, z, x, dense = _run_continuous(model, controller, trajectory, act.effectiveness, q_init, dq_init, opts)
        tau, applied, hits = None, None, np.zeros((t.shape[0], controller.n_delta))
        held, flags, stops = None, np.zeros((t.shape[0], 0, n)), np.zeros((t.shape[0], n))
    wall = _time.perf_counter() - started
    info = {"mode": opts.mode, "engine": engine, "engine_reason": reason if opts.mode == "sampled" else None,
            "compiled_from": compiled_from if opts.mode == "sampled" else None,
            "options": opts.model_dump(mode="json"), "wall_time_s": wall,
            "actuation": act.describe(), "sensor": sensor.describe() if sensor else None,
            "joint_limits": limits.describe() if limits else None}
    info.update(meta or {})
    res = _assemble(model, controller, trajectory, act, t, z, x, tau, applied, hits, info, dense)
    res.stage_flags = {name: flags[:, i, :] for i, name in enumerate(act.stage_names)}
    res.stage_flags["joint_limit"] = stops
    if held is not None and not isinstance(act, IdealActuation):
        res.duty = held  # what the chain held over each sample (the PWM duty after its limiters)
    return res


def _run_sampled(model, controller, trajectory, act, q0, dq0, opts, sensor, limits):
    n = model.n_joints
    h = opts.period
    n_samples = opts.n_samples
    hs = h / opts.substeps
    t = np.arange(n_samples + 1) * h
    z_rec = np.empty((n_samples + 1, 2 * n))
    x_rec = np.empty((n_samples + 1, controller.n_state))
    tau_rec = np.empty((n_samples + 1, n))
    held_rec = np.empty((n_samples + 1, n))
    applied_rec = np.empty((n_samples + 1, n))
    flag_rec = np.zeros((n_samples + 1, len(act.stage_names), n))
    stop_rec = np.zeros((n_samples + 1, n))
    hits = np.zeros((n_samples + 1, controller.n_delta))
    z = np.concatenate((q0, dq0))
    x = controller.init()
    act_state = act.init()
    sens_state = sensor.init(q0) if sensor else None
    bound = opts.state_bound
    for k in range(n_samples + 1):
        tk = t[k]
        z_rec[k] = z
        x_rec[k] = x
        if sensor is None:
            q_m, dq_m = z[:n], z[n:]
        else:
            q_m, dq_m, sens_state = sensor.measure(sens_state, z[:n], z[n:], h)
        qd, dqd, ddqd = trajectory.evaluate(tk)
        tau, dx = controller.evaluate(x, tk, q_m, dq_m, qd, dqd, ddqd)
        _check_finite_bounded(tk, "tau", tau, np.inf)
        tau_rec[k] = tau
        held, act_state, flag_rec[k] = act.sample(act_state, tk, tau, h)
        held_rec[k] = held
        applied_rec[k] = act.torque(tk, held, z[n:])  # what the plant receives at the sample instant
        if k == n_samples:
            break
        x, hits[k + 1] = controller.advance(x, dx, h)
        for j in range(opts.substeps):
            z = rk4_step(_plant_rhs, tk + j * hs, z, hs, held, model, act)
            if limits is not None:
                z, on_stop = limits.apply(z)
                stop_rec[k + 1] = np.maximum(stop_rec[k + 1], on_stop)
        # One cheap test per step (NaN fails it too); name the signal only when it fails.
        if not (np.max(np.abs(z)) <= bound and (x.size == 0 or np.max(np.abs(x)) <= bound)):
            t_next = t[k + 1]
            _check_finite_bounded(t_next, "q", z[:n], bound)
            _check_finite_bounded(t_next, "dq", z[n:], bound)
            _check_finite_bounded(t_next, "controller state", x, bound)
    return t, z_rec, x_rec, tau_rec, held_rec, applied_rec, flag_rec, stop_rec, hits


def _run_continuous(model, controller, trajectory, lam, q0, dq0, opts):
    n = model.n_joints
    bound = opts.state_bound

    def rhs(t: float, y: FloatArray) -> FloatArray:
        q, dq, x = y[:n], y[n : 2 * n], y[2 * n :]
        qd, dqd, ddqd = trajectory.evaluate(t)
        tau, dx = controller.evaluate(x, t, q, dq, qd, dqd, ddqd)
        ddq = forward_dynamics_kernel(model.kernels, model.theta, q, dq, lam.apply(t, tau))
        out = np.concatenate((dq, ddq, dx))
        if not np.all(np.isfinite(out)):
            raise SimulationDiverged(t, "state derivative", float(out[~np.isfinite(out)][0]), bound)
        return out

    def leaves_bound(t: float, y: FloatArray) -> float:
        return bound - float(np.max(np.abs(y)))

    leaves_bound.terminal = True  # type: ignore[attr-defined]

    dt = opts.record_dt or opts.period
    n_rec = int(round(opts.t_final / dt))
    t_grid = np.arange(n_rec + 1) * dt
    t_grid[-1] = min(t_grid[-1], opts.t_final)
    cuts = [0.0] + sorted(b for b in lam.breakpoints if 0.0 < b < opts.t_final) + [opts.t_final]
    y = np.concatenate((q0, dq0, controller.init()))
    ys = np.empty((t_grid.shape[0], y.shape[0]))
    pieces = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        is_last = b == cuts[-1]
        mask = (t_grid >= a) & ((t_grid <= b) if is_last else (t_grid < b))
        sol = solve_ivp(
            rhs, (a, b), y, method=opts.method, t_eval=t_grid[mask], rtol=opts.rtol, atol=opts.atol,
            max_step=opts.max_step, events=leaves_bound, dense_output=True,
        )
        if sol.status == 1:
            t_ev = float(sol.t_events[0][0])
            y_ev = sol.y_events[0][0]
            raise SimulationDiverged(t_ev, _name_of(int(np.argmax(np.abs(y_ev))), n), float(np.max(np.abs(y_ev))), bound)
        if sol.status != 0:
            # the last accepted step is where the solver gave up (sol.t holds only the recording grid)
            reached = float(sol.sol.t_max) if sol.sol is not None else (float(sol.t[-1]) if sol.t.size else a)
            raise SimulationDiverged(reached, f"ODE solver state (solver stopped: {sol.message})", np.nan, bound)
        ys[mask] = sol.y.T
        pieces.append((a, b, sol.sol))
        y = sol.sol(b)

    def dense(t: float) -> FloatArray:
        for a, b, fn in pieces:
            if t <= b:
                return fn(max(t, a))
        return pieces[-1][2](t)

    return t_grid, ys[:, : 2 * n], ys[:, 2 * n :], dense


def _name_of(index: int, n: int) -> str:
    if index < n:
        return f"q{index + 1}"
    if index < 2 * n:
        return f"dq{index - n + 1}"
    return f"controller state[{index - 2 * n}]"


def _assemble(model, controller, trajectory, act, t, z, x, tau_rec, applied, hits, info, dense) -> SimulationResult:
    n = model.n_joints
    size = t.shape[0]
    q, dq = z[:, :n], z[:, n:]
    qd, dqd, ddqd = trajectory.evaluate_many(t)
    if tau_rec is None:  # continuous mode: the law is pure, so re-evaluating it is exact
        tau = np.empty((size, n))
        for k in range(size):
            tau[k], _ = controller.evaluate(x[k], t[k], q[k], dq[k], qd[k], dqd[k], ddqd[k])
    else:
        tau = tau_rec
    delta = act.effectiveness.delta_many(t)
    if applied is not None:  # sampled mode: recorded by the loop, sample by sample
        tau_applied = applied
    else:  # continuous mode: the ideal actuator's Lambda(t) tau at each recorded instant
        tau_applied = np.array([act.effectiveness.apply(float(tk), tk_tau) for tk, tk_tau in zip(t, tau, strict=True)])
    e = qd - q
    r = controller.filtered_error(e, dqd - dq)
    lyap = None
    if isinstance(controller, AdaptiveController):
        inertia = None
        if info.get("engine") == "compiled":  # the same kernel, compiled, over all samples at once
            from . import compiled

            inertia = compiled.inertia_batch(model, q)
        if inertia is None:
            inertia = np.array([model.kernels.inertia(model.theta, qk) for qk in q]).reshape(size, n, n)
        lyap = controller.lyapunov(x, inertia, e, r, model.parameters, delta)
    phi_hat = controller.phi_hat(x)
    delta_hat = controller.delta_hat(x)
    meta = {
        "model": model.name, "true_parameters": model.parameter_dict(),
        "parameter_units": list(getattr(model, "parameter_units", ()) or ()), "controller": controller.name,
        "controller_settings": controller.settings(), "trajectory": trajectory.describe(),
        "effectiveness": act.effectiveness.describe(),
    }
    meta.update(info)
    return SimulationResult(
        t=t, q=q, dq=dq, qd=qd, dqd=dqd, e=e, r=r, tau=tau, tau_applied=tau_applied, delta=delta,
        phi_hat=phi_hat, delta_hat=delta_hat, bound_hits=hits if controller.n_delta else np.zeros((size, n)),
        lyapunov=lyap, meta=meta, parameter_names=model.parameter_names if controller.n_phi else (), dense=dense,
        states=controller.state_signals(x),
    )
