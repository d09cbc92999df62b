"""Closed-loop simulation in sampled-data (default) or continuous mode.

Sampled-data semantics (as on the real arm, and as Drake does it): the plant is continuous; at each
sample instant ``t_k = k h`` the controller reads ``q(t_k), dq(t_k)``, computes ``tau_k`` and the
derivative of its state; ``tau_k`` goes through the actuation and its held input stays until
``t_{k+1}`` while the plant is integrated by RK4 sub-steps; the controller state then advances by
one sample.  Nothing stateful is ever called from inside an integrator stage.  The loop is written
once, in :mod:`adaptarm.simulation.sampled_loop`; both engines run it (:mod:`.binding`,
:mod:`.compiled`).

Continuous mode puts the controller and its adaptation inside the ODE (the setting of the proofs)
and uses :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import os
import time as _time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray, as_vector
from ..actuators.chain import Actuation, IdealActuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError, SimulationDiverged
from ..laws.controllers import AdaptiveController, Controller
from ..models.base import KernelModel
from ..models.identifiable import parameters_in
from ..trajectories.trajectories import Trajectory
from .binding import (
    LoopComponents,
    check_shapes,
    loop_arguments,
    python_namespace,
    run_loop,
    state_names,
    why_not_compiled,
)
from .options import SimulationOptions
from .plant import JointLimits, Sensor
from .result import MATRIX_SIGNALS, RUNNING_SUMS, SimulationResult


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
    if limits is not None and limits.lower.shape[0] != n:
        raise ParameterError("limits", f"has {limits.lower.shape[0]} joints, the model has {n}")
    _check_signal_names(controller, act)
    q_init = as_vector("q0", q0, n)
    dq_init = np.zeros(n) if dq0 is None else as_vector("dq0", dq0, n)
    peak = float(max(np.max(np.abs(q_init)), np.max(np.abs(dq_init))))
    if not peak < opts.state_bound:  # else the run 'diverges' at t = 0
        raise ParameterError("state_bound", f"must exceed the initial state's largest |q|, |dq| = {peak:g}, got "
                                            f"{opts.state_bound:g}")
    started = _time.perf_counter()
    engine, reason, compiled_from = "python", None, None
    if opts.mode == "continuous" and (not isinstance(act, IdealActuation) or sensor or limits):
        raise ParameterError("mode", "continuous mode supports only the ideal actuator, exact sensing and no joint limits")
    records = None
    if isinstance(controller, AdaptiveController):
        parameters_in(controller.model, model)  # refused before the run, not after it
    check_memory(n, controller, act, opts)
    if opts.mode == "sampled":
        parts = LoopComponents(model, controller, trajectory, act, sensor, limits)
        check_shapes(parts, q_init, dq_init, opts)  # before either engine: nothing broadcast without a word
        records, engine, reason, compiled_from = _run_sampled(parts, q_init, dq_init, opts)
    else:
        parts = LoopComponents(model, controller, trajectory, act)
        check_shapes(parts, q_init, dq_init, opts)
        rhs, engine, reason, compiled_from = _continuous_rhs(parts, q_init, dq_init, opts)
        t, z, x, dense = _run_continuous(rhs, model, controller, act.effectiveness, q_init, dq_init, opts)
    wall = _time.perf_counter() - started
    info = {"mode": opts.mode, "engine": engine, "engine_reason": reason, "compiled_from": compiled_from,
            "options": opts.model_dump(mode="json"), "wall_time_s": wall,
            "actuation": act.describe(), "sensor": sensor.describe() if sensor else None,
            "joint_limits": limits.describe() if limits else None}
    info.update(meta or {})
    if records is not None:
        res = _assemble_sampled(model, controller, trajectory, act, records, info)
    else:
        res = _assemble_continuous(model, controller, trajectory, act, t, z, x, info, dense)
        _continuous_totals(res, controller, trajectory, act.effectiveness, dense, opts)
    problems = result_problems(res, controller)
    if problems:
        res.meta["problems"] = problems
        warnings.warn("result not trustworthy: " + "; ".join(problems), ResultWarning, stacklevel=2)
    return res


class LargeRunWarning(UserWarning):
    """A run will hold a large trace in memory (see :func:`check_memory`)."""


WARN_BYTES = 2 * 1024**3  # a run that needs more than this in memory is announced
RESULT_COPIES = 3  # the records, the result's derived signals (e, r, V, ...) and a table when saved


def available_memory() -> int | None:
    """Bytes of memory available now (Linux ``MemAvailable``; else the physical memory), or None."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def estimate_bytes(n_joints: int, controller: Controller, act: Actuation, opts: SimulationOptions) -> tuple[int, int]:
    """``(recorded samples, bytes)`` a run's trace will take in memory, records and result together."""
    from .binding import record_sizes
    from .loop_data import record_bytes, recorded_rows

    if opts.mode == "sampled":
        rows = recorded_rows(opts.n_samples, opts.record_every)
    else:
        rows = int(round(opts.t_final / opts.recording_interval)) + 1
    sizes = record_sizes(n_joints, controller, act, len(controller.init()))
    per = record_bytes(sizes, rows)
    return rows, RESULT_COPIES * per


def check_memory(n_joints: int, controller: Controller, act: Actuation, opts: SimulationOptions) -> None:
    """Refuse a run whose trace cannot fit in the available memory, and warn above :data:`WARN_BYTES`;
    both say how to decimate (``record_every``) or shorten (``t_final``)."""
    rows, need = estimate_bytes(n_joints, controller, act, opts)
    free = available_memory()
    gib = need / 1024**3
    def how(target: float) -> str:
        if opts.mode == "sampled":
            return f"record every k-th sample (record_every={max(2, int(np.ceil(need / target))) * opts.record_every}) or shorten t_final"
        return "record less often (a larger record_dt or record_every) or shorten t_final"

    if free is not None and need > 0.8 * free:
        raise ParameterError("record_every" if opts.mode == "sampled" else "record_dt",
                             f"the run would keep {rows:,} samples, about {gib:.1f} GiB, and {free / 1024**3:.1f} "
                             f"GiB are available: {how(0.5 * free)}")
    if need > WARN_BYTES:
        warnings.warn(f"the run keeps {rows:,} samples in memory, about {gib:.1f} GiB; to use less, {how(WARN_BYTES)}",
                      LargeRunWarning, stacklevel=3)


class ResultWarning(UserWarning):
    """A completed run's result cannot be trusted (see :func:`result_problems`)."""


def result_problems(res: SimulationResult, controller: Controller) -> list[str]:
    """What makes a completed run's result untrustworthy: fewer than two recorded samples, a metric
    that is not finite, or a bounded effectiveness estimate outside its bounds (beyond round-off) or
    at or below -1, where I + delta_hat is singular.  Empty when the result is sound."""
    problems = []
    if res.t.shape[0] < 2:
        problems.append(f"only {res.t.shape[0]} recorded sample(s); at least 2 are needed for the metrics")
    m = res.metrics.to_dict()
    bad = [k for k, v in m.items() if not np.all(np.isfinite(np.asarray(v, dtype=float)))]
    if bad:
        problems.append(f"metrics not finite: {', '.join(bad)}")
    lower, upper = getattr(controller, "lower", None), getattr(controller, "upper", None)
    if controller.n_delta and lower is not None and upper is not None:
        d = res.delta_hat
        slack = 1e-4 * (upper - lower)  # beyond what an ODE solver overshoots a smooth projection by
        for j in range(d.shape[1]):
            low, high = float(np.min(d[:, j])), float(np.max(d[:, j]))
            if low <= -1.0 or low < lower[j] - slack[j] or high > upper[j] + slack[j]:
                problems.append(f"delta_hat{j + 1} reached [{low:.6g}, {high:.6g}], outside its bounds "
                                f"[{lower[j]:.6g}, {upper[j]:.6g}]" + (" and through -1" if low <= -1.0 else ""))
    return problems


RESERVED_NAMES = frozenset((*MATRIX_SIGNALS, "t", "lyapunov", "V", "duty", "joint_limit"))


def _check_signal_names(controller: Controller, act: Actuation) -> None:
    """Stage outputs, stage flags and controller state groups are recorded by name: the names must be
    distinct from each other and from the result's own signals."""
    groups = [g for g, _ in controller.state_layout() if g not in ("phi_hat", "delta_hat")]
    seen: dict[str, str] = {}
    for role, names in (("controller state group", groups), ("actuation output", act.output_names),
                        ("actuation stage", act.stage_names)):
        for name in names:
            if name in RESERVED_NAMES:
                raise ParameterError(role, f"name {name!r} is taken by a result signal; reserved: "
                                           f"{', '.join(sorted(RESERVED_NAMES))}")
            if name in seen:
                raise ParameterError(role, f"name {name!r} is used twice (also a {seen[name]})")
            seen[name] = role


def _run_sampled(parts: LoopComponents, q0: FloatArray, dq0: FloatArray, opts: SimulationOptions):
    """The loop's records on the engine the options ask for: ``(records, engine, reason, compiled_from)``.

    ``engine="auto"`` compiles only when every component has kernels (:func:`.binding.why_not_compiled`)
    and numba compiles them, and the compiled run's first samples equal the Python engine's;
    otherwise it runs on Python and ``reason`` says why.  ``engine="compiled"`` raises instead.
    """

    def on_compiled() -> tuple[Any, str, str | None]:
        from . import compiled

        out, guard, where = compiled.run_compiled(parts, q0, dq0, opts)
        first = opts.model_copy(update={"t_final": min(opts.t_final, 2.0 * opts.period), "record_every": 1})
        return out, where, compiled.first_samples_mismatch(_run_python(parts, q0, dq0, first), guard)

    return _on_engine(parts, opts, on_compiled, lambda: _run_python(parts, q0, dq0, opts))


def _on_engine(parts: LoopComponents, opts: SimulationOptions, on_compiled: Any, on_python: Any):
    """The engine choice of both modes: ``(value, engine, reason, compiled_from)``.

    ``on_compiled()`` returns ``(value, where, mismatch)``, ``mismatch`` None when the compiled value
    agrees with the Python engine's (or raises ``NotCompilable``); ``on_python()`` the Python value.
    ``engine="compiled"`` raises where ``auto`` would fall back to Python.
    """
    reason = "engine='python' requested" if opts.engine == "python" else why_not_compiled(parts)
    if reason is None:
        from . import compiled

        try:
            value, where, reason = on_compiled()
            if reason is None:
                return value, "compiled", None, where
        except compiled.NotCompilable as exc:  # e.g. a user model whose kernels are plain Python
            reason = str(exc)
    if opts.engine == "compiled":
        raise ParameterError("engine", f"'compiled' cannot run this simulation: {reason}")
    return on_python(), "python", reason, None


def _run_python(parts: LoopComponents, q0: FloatArray, dq0: FloatArray, opts: SimulationOptions):
    return run_loop(python_namespace(parts)["loop"], loop_arguments(parts, q0, dq0, opts), opts)


def _continuous_rhs(parts: LoopComponents, q0: FloatArray, dq0: FloatArray, opts: SimulationOptions):
    """The loop source's ``continuous_rhs`` as ``f(t, y)`` on the engine the options ask for:
    ``(f, engine, reason, compiled_from)``, as :func:`_run_sampled` decides (``auto`` compiles when
    every component has kernels and the compiled derivative at the initial state equals Python's)."""
    n = parts.model.n_joints
    python = python_namespace(parts)["continuous_rhs"]
    y0 = np.concatenate((q0, dq0, np.asarray(parts.controller.init(), dtype=float)))
    placeholders = parts.placeholder_parameters()

    def on_python(t: float, y: FloatArray) -> FloatArray:
        return python(t, y, n, placeholders)

    def on_compiled() -> tuple[Any, str, str | None]:
        from numba.core.errors import NumbaError

        from . import compiled

        module, where = compiled.loop_module(parts)
        fn, args = module.continuous_rhs, (n, parts.kernel_parameters())

        def rhs(t: float, y: FloatArray) -> FloatArray:
            return fn(t, y, *args)

        try:
            compiled.first_call(module, "continuous_rhs", parts, 0.0, y0, *args)
            ours = rhs(0.0, y0)
            theirs = on_python(0.0, y0)
        except NumbaError as exc:
            raise compiled.NotCompilable(str(exc).strip().splitlines()[0][:300]) from None
        scale = max(1.0, float(np.max(np.abs(theirs))))
        if np.allclose(ours, theirs, rtol=1e-9, atol=1e-9 * scale):
            return rhs, where, None
        return rhs, where, (f"the compiled state derivative at t = 0 differs from the Python engine's (max "
                            f"difference {float(np.max(np.abs(ours - theirs))):.3g})")

    return _on_engine(parts, opts, on_compiled, lambda: on_python)


def _run_continuous(closed_loop, model, controller, lam, q0, dq0, opts):
    from scipy.integrate import (
        solve_ivp,  # here: its import costs a third of a second, sampled runs do not need it
    )

    n = model.n_joints
    bound = opts.state_bound

    def rhs(t: float, y: FloatArray) -> FloatArray:
        out = closed_loop(t, y)
        if not np.all(np.isfinite(out)):
            raise SimulationDiverged(t, "state derivative", float(out[~np.isfinite(out)][0]), bound)
        return out

    # per entry of y = (q, dq, x): the state bound, or none for a controller's coordinates (BAC's log-odds)
    bounds = np.concatenate((np.full(2 * n, bound), controller.state_bounds(bound)))

    def margins(y: FloatArray) -> FloatArray:
        return np.where(np.isfinite(y), bounds - np.abs(y), -1.0)

    def leaves_bound(t: float, y: FloatArray) -> float:
        return float(np.min(margins(y)))

    leaves_bound.terminal = True  # type: ignore[attr-defined]

    dt = opts.recording_interval
    n_rec = int(round(opts.t_final / dt))
    t_grid = np.arange(n_rec + 1) * dt
    t_grid[-1] = min(t_grid[-1], opts.t_final)
    cuts = [0.0] + sorted(b for b in lam.breakpoints if 0.0 < b < opts.t_final) + [opts.t_final]
    y = np.concatenate((q0, dq0, controller.init()))
    if leaves_bound(0.0, y) < 0.0:  # already beyond: the solver's event only sees a crossing
        worst = int(np.argmin(margins(y)))
        raise SimulationDiverged(0.0, _name_of(worst, n, controller), float(y[worst]), float(bounds[worst]))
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
            worst = int(np.argmin(margins(y_ev)))
            raise SimulationDiverged(t_ev, _name_of(worst, n, controller), float(y_ev[worst]), float(bounds[worst]))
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


def _name_of(index: int, n: int, controller: Controller) -> str:
    if index < n:
        return f"q{index + 1}"
    if index < 2 * n:
        return f"dq{index - n + 1}"
    names = state_names(controller)
    k = index - 2 * n
    return names[k] if k < len(names) else f"controller state[{k}]"


def _result(model, controller, trajectory, act, info, t, q, dq, qd, dqd, tau, tau_applied, delta, x, hits, inertia,
            dense=None) -> SimulationResult:
    """The result from recorded signals; the analysis (errors, estimates, Lyapunov function) vectorised."""
    n = model.n_joints
    e = qd - q
    r = controller.filtered_error(e, dqd - dq)
    lyap = None
    # the estimates are in the controller model's parameters (a base model's beta, say): so are their
    # labels and the true values beside them
    labels, truth, units = model.parameter_names, model.parameter_dict(), getattr(model, "parameter_units", ()) or ()
    if isinstance(controller, AdaptiveController):
        true_phi = parameters_in(controller.model, model)
        def lyap() -> FloatArray:  # on first read of result.lyapunov (sweeps never read it)
            return controller.lyapunov(x, inertia, e, r, true_phi, delta)
        if tuple(controller.model.parameter_names) != tuple(model.parameter_names):
            labels = controller.model.parameter_names
            truth = dict(zip(labels, (float(v) for v in true_phi), strict=True))
            units = getattr(controller.model, "parameter_units", ()) or ()
    meta = {
        "model": model.name, "true_parameters": truth,
        "parameter_units": list(units), "controller": controller.name,
        "controller_settings": controller.settings(), "trajectory": trajectory.describe(),
        "effectiveness": act.effectiveness.describe(),
    }
    meta.update(info)
    return SimulationResult(
        t=t, q=q, dq=dq, qd=qd, dqd=dqd, e=e, r=r, tau=tau, tau_applied=tau_applied, delta=delta,
        phi_hat=controller.phi_hat(x), delta_hat=controller.delta_hat(x),
        bound_hits=hits if controller.n_delta else np.zeros((t.shape[0], n)),
        lyapunov=lyap, meta=meta, parameter_names=labels if controller.n_phi else (), dense=dense,
        states=controller.state_signals(x),
    )


def _assemble_sampled(model, controller, trajectory, act, out, info) -> SimulationResult:
    """Everything as the loop recorded it, sample by sample (``out``: a :class:`~.loop_data.LoopOutput`):
    nothing is re-evaluated afterwards."""
    rec, n = out.records, model.n_joints
    res = _result(model, controller, trajectory, act, info, out.t, rec.z[:, :n], rec.z[:, n:], rec.reference[:, 0],
                  rec.reference[:, 1], rec.tau, rec.delivered, rec.delta, rec.x, rec.bound_hits, rec.inertia)
    res.totals = _totals(out.tallies, act.stage_names, controller)
    res.running = {name: rec.running[:, i, :] for i, name in enumerate(RUNNING_SUMS)}
    res.running.update({f"count_{name}": rec.running_counts[:, i, :]
                        for i, name in enumerate((*act.stage_names, "joint_limit"))})
    if controller.n_delta:
        res.running["bound_enforcements"] = rec.running_hits
    res.stage_outputs = {name: rec.outputs[:, i, :] for i, name in enumerate(act.output_names)}
    res.stage_flags = {name: rec.flags[:, i, :] for i, name in enumerate(act.stage_names)}
    res.stage_flags["joint_limit"] = rec.joint_stops
    if not isinstance(act, IdealActuation):
        res.duty = rec.held  # what the chain held over each sample (for the PWM chain: the duty after its limiters)
    return res


def _totals(tallies: Any, stages: tuple[str, ...], controller: Controller) -> dict[str, Any]:
    """The run's integrals, peaks and counts as the loop accumulated them at every sample (exact
    whatever the trace's decimation): what :func:`~adaptarm.analysis.metrics.metrics_from_totals`,
    :meth:`SimulationResult.stage_fraction` and :attr:`SimulationResult.bound_enforcements` read."""
    sums, counts = tallies.sums, tallies.counts
    n = sums.shape[1]
    return {
        "samples": tallies.n_samples + 1, "duration": tallies.n_samples * tallies.period,
        "ise": sums[0].tolist(), "ist": sums[1].tolist(), "ist_applied": sums[2].tolist(),
        "max_abs_error": sums[3].tolist(), "error_norm_integral": float(sums[4, 0]),
        "stage_counts": {name: counts[i].tolist() for i, name in enumerate((*stages, "joint_limit"))},
        "bound_enforcements": [int(v) for v in tallies.hits] if controller.n_delta else [0] * n,
    }


def _continuous_totals(res: SimulationResult, controller: Controller, trajectory: Trajectory, lam: Effectiveness,
                       dense: Any, opts: SimulationOptions) -> None:
    """Continuous mode's totals and running sums, on a grid at least as fine as the controller rate
    whatever ``record_dt``: the solver's dense output gives the state between recorded samples, so
    a coarse recording keeps the metrics of a fine one (trapezoidal rule, as :func:`compute_metrics`
    on a trace recorded at ``1/rate_hz``)."""
    from scipy.integrate import cumulative_trapezoid

    t = res.t
    if t.shape[0] < 2:
        return
    m = max(1, int(np.ceil((t[1] - t[0]) / opts.period - 1e-9)))  # fine points per recorded interval
    if m == 1:
        fine, e, tau, applied = t, res.e, res.tau, res.tau_applied
    else:
        fine = np.append((t[:-1, None] + np.diff(t)[:, None] * (np.arange(m) / m)).ravel(), t[-1])
        n = res.n_joints
        y = np.array([dense(float(tk)) for tk in fine])
        qd, dqd, ddqd = trajectory.evaluate_many(fine)
        e = qd - y[:, :n]
        tau = np.array([controller.evaluate(y[k, 2 * n:], float(fine[k]), y[k, :n], y[k, n:2 * n], qd[k], dqd[k],
                                            ddqd[k])[0] for k in range(fine.shape[0])])
        applied = np.array([lam.apply(float(tk), tk_tau) for tk, tk_tau in zip(fine, tau, strict=True)])
    norm = np.sqrt(np.sum(e * e, axis=1))
    cum = {"ise": cumulative_trapezoid(e * e, fine, axis=0, initial=0.0),
           "ist": cumulative_trapezoid(tau * tau, fine, axis=0, initial=0.0),
           "ist_applied": cumulative_trapezoid(applied * applied, fine, axis=0, initial=0.0),
           "max_abs_error": np.maximum.accumulate(np.abs(e), axis=0),
           "error_norm_integral": np.repeat(cumulative_trapezoid(norm, fine, initial=0.0)[:, None], e.shape[1], axis=1)}
    res.running = {name: values[::m] for name, values in cum.items()}
    res.totals = {"samples": int(t.shape[0]), "duration": float(t[-1] - t[0]),
                  **{name: cum[name][-1].tolist() for name in ("ise", "ist", "ist_applied", "max_abs_error")},
                  "error_norm_integral": float(cum["error_norm_integral"][-1, 0]), "stage_counts": {},
                  "bound_enforcements": [0] * e.shape[1]}


def _assemble_continuous(model, controller, trajectory, act, t, z, x, info, dense) -> SimulationResult:
    """Continuous mode: the law is pure, so evaluating it at the recorded states is exact."""
    n = model.n_joints
    size = t.shape[0]
    q, dq = z[:, :n], z[:, n:]
    qd, dqd, ddqd = trajectory.evaluate_many(t)
    tau = np.empty((size, n))
    for k in range(size):
        tau[k], _ = controller.evaluate(x[k], t[k], q[k], dq[k], qd[k], dqd[k], ddqd[k])
    lam = act.effectiveness
    delta = lam.delta_many(t)
    applied = np.array([lam.apply(float(tk), tk_tau) for tk, tk_tau in zip(t, tau, strict=True)]).reshape(size, n)
    inertia = np.array([model.kernels.inertia(model.theta, qk) for qk in q]).reshape(size, n, n)
    res = _result(model, controller, trajectory, act, info, t, q, dq, qd, dqd, tau, applied, delta, x,
                  np.zeros((size, controller.n_delta)), inertia, dense)
    res.stage_flags = {"joint_limit": np.zeros((size, n))}
    return res
