"""The sampled-data closed loop: the one source of adaptarm's simulation loop, for every engine.

The loop composes the components of a run, each through a pure function of its parameters and its
explicit state (the names below, bound by the engine):

============================  =========================================================  ==========
loop name                     call                                                       component
============================  =========================================================  ==========
``reference``                 ``(params, t) -> (qd, dqd, ddqd)``                         trajectory
``measure``                   ``(params, state, q, dq, h) -> (q_m, dq_m, state)``        sensor
``control``                   ``(params, x, t, q_m, dq_m, qd, dqd, ddqd) -> (tau, dx)``  controller
``advance``                   ``(params, x, dx, h, n_bounded) -> (x_next, hits)``        controller
``effectiveness_delta``       ``(params, t) -> delta``                                   effectiveness
``actuate``                   ``(params, state, t, lam, tau, h) -> (held, state,         actuation
                              outputs, flags)``
``deliver``                   ``(params, t, lam, held, dq) -> torque``                   actuation
``drive``                     ``(params, t, lam, held, q, dq, w) -> (torque, dw)``        actuation with
                                                                                         drivetrain states
``inertia`` ... ``bias``      the model's kernels ``(theta, ...)``; ``bias`` = C dq + G   plant
                              + F (default: from ``coriolis``, ``gravity``, ``friction``)
``limit``                     ``(params, z) -> (z, on_stop)``                            joint limits
============================  =========================================================  ==========

At each sample ``t_k = k h`` it records the plant and controller states, measures, evaluates the
reference and the control law, evaluates ``Lambda(t_k) = I + delta(t_k)`` and passes the torque
through the actuation, whose held input stays constant until ``t_{k+1}`` (zero-order hold); the
controller state then advances by one sample and the plant is integrated over the period by RK4
sub-steps (the actuation's ``deliver`` gives the joint torque at each stage), with the joint limits
enforced after each sub-step.  An actuation may own continuous states of its own, ``w`` (a drivetrain:
the motor's angle and speed behind a gear's backlash): its ``drive`` kernel gives the joint torque and
``dw``, and the loop integrates ``(q, dq, w)`` together; ``state[0]`` then holds ``w`` after ``(q, dq)``
(without one, ``drive`` is ``deliver`` and ``w`` is empty, which changes no arithmetic).  Nothing stateful is called from inside an integrator stage.

How the engines run this file:

* the Python engine (the reference) executes it as it stands, with the names bound to the
  components' Python methods (:mod:`adaptarm.simulation.binding`), so that any component runs, a
  user's Python-only one included;
* the compiled engine (:mod:`adaptarm.simulation.compiled`) writes a copy in which the names are
  imports of the components' kernels and ``COMPILE = True``, and numba compiles and caches it.  A
  controller is compiled through its ``law_kernel`` (with the regressor of its model) and
  ``advance_kernel``: :func:`control_by_kernels`, :func:`advance_by_kernels`.
"""

import numpy as np

from adaptarm._kernel import matvec
from adaptarm.models.base import spd_solve
from adaptarm.simulation.integrators import rk4_into, rk4_into_for

COMPILE = False  # the compiled engine's copy says True
CACHE = False

if COMPILE:
    import numba

    def _jit(fn):
        return numba.njit(cache=CACHE)(fn)
else:

    def _jit(fn):
        return fn


inertia = coriolis = gravity = friction = bias = forward_dynamics_into = reference = measure = control = advance = effectiveness_delta = actuate = deliver = drive = limit = regressor = controller_law = controller_advance = None  # @components: bound by the engine


@_jit
def control_by_kernels(ctrl_params, x, t, q, dq, qd, dqd, ddqd):
    """A kernel controller's law: ``ctrl_params = (theta of the controller's model, gains)``."""
    theta, gains = ctrl_params
    return controller_law(gains, x, qd - q, dqd - dq, regressor(theta, qd, dqd, ddqd))


@_jit
def advance_by_kernels(ctrl_params, x, dx, h, n_bounded):
    return controller_advance(ctrl_params[1], x, dx, h, n_bounded)


if COMPILE:
    control, advance = control_by_kernels, advance_by_kernels


@_jit
def bias_from_terms(theta, q, dq):
    """``C(q, dq) dq + G(q) + F(dq)`` from the model's terms: the plant's bias for a model without a
    ``bias`` kernel of its own (a tree model computes it by one Newton-Euler pass instead)."""
    return matvec(coriolis(theta, q, dq), dq) + gravity(theta, q) + friction(theta, dq)


if bias is None:
    bias = bias_from_terms


@_jit
def forward_dynamics_from_terms(theta, q, dq, torque, out):
    """``out = M(q)^-1 (torque - bias(q, dq))`` by the model's inertia and bias kernels: the plant's
    accelerations for a model without a ``forward_dynamics_into`` kernel of its own (a model whose
    equations are symbolic has one generated as scalar code, which allocates nothing)."""
    ddq = spd_solve(inertia(theta, q), torque - bias(theta, q, dq))
    for i in range(ddq.shape[0]):
        out[i] = ddq[i]


if forward_dynamics_into is None:
    forward_dynamics_into = forward_dynamics_from_terms


@_jit
def drive_from_deliver(act_params, t, lam, held, q, dq, w):
    """An actuation without drivetrain states: ``deliver``'s torque; ``w`` is empty, and so its derivative
    (``w`` itself: no allocation in the integrator's stages)."""
    return deliver(act_params, t, lam, held, dq), w


if drive is None:
    drive = drive_from_deliver


@_jit
def plant_rhs_into(t, z, out, held, plant_params, eff_params, act_params):
    """``out = z' = (dq, M(q)^-1 (torque - C dq - G - F), dw)`` with the actuation's torque for the held
    input (``z = (q, dq, w)``, ``w`` the actuation's drivetrain states, usually none)."""
    n = held.shape[0]
    q, dq, w = z[:n], z[n:2 * n], z[2 * n:]
    torque, dw = drive(act_params, t, 1.0 + effectiveness_delta(eff_params, t), held, q, dq, w)
    for i in range(n):
        out[i] = dq[i]
    forward_dynamics_into(plant_params, q, dq, torque, out[n:2 * n])
    for i in range(dw.shape[0]):
        out[2 * n + i] = dw[i]


@_jit
def continuous_rhs(t, y, n, plant_params, ref_params, ctrl_params, eff_params, act_params):
    """Continuous mode's closed loop ``y' = f(t, y)``, ``y = (q, dq, x)``, for scipy's ``solve_ivp``:
    the law at the exact state, its torque delivered by the (ideal) actuation as it stands."""
    q, dq, x = y[:n], y[n:2 * n], y[2 * n:]
    qd, dqd, ddqd = reference(ref_params, t)
    tau, dx = control(ctrl_params, x, t, q, dq, qd, dqd, ddqd)
    torque = deliver(act_params, t, 1.0 + effectiveness_delta(eff_params, t), tau, dq)
    out = np.empty(y.shape[0])
    out[:n] = dq
    out[n:2 * n] = spd_solve(inertia(plant_params, q), torque - bias(plant_params, q, dq))
    out[2 * n:] = dx
    return out


# RK4 calling plant_rhs_into directly (a function passed as an argument value numba could not cache):
# ``plant_step_into(t, z, h, work, held, plant_params, eff_params, act_params)`` advances z in place
plant_step_into = rk4_into_for(plant_rhs_into) if COMPILE else rk4_into(plant_rhs_into)


@_jit
def plant_step(t, z, h, held, plant_params, eff_params, act_params):
    """One RK4 step of the plant as a new state (for a caller outside the loop: the sim backend)."""
    out = z.copy()
    plant_step_into(t, out, h, np.empty((5, z.shape[0])), held, plant_params, eff_params, act_params)
    return out


@_jit
def record_row(k, n_samples, every):
    """The trace row of sample ``k``, or -1: every ``every``-th sample is recorded, and the last one."""
    if k % every == 0:
        return k // every
    if k == n_samples:
        return n_samples // every + 1
    return -1


@_jit
def loop(plant_params, ref_params, sense_params, ctrl_params, n_bounded, eff_params, act_params, lim_params,
         n_samples, h, substeps, bound, record_inertia, every, k_first, k_last, state, records, tallies):
    """Run samples ``k_first`` to ``k_last`` (inclusive) of a run of ``n_samples`` periods of ``h``.

    ``state = (z, x, s, a)``: plant, controller, sensor and actuation states at ``k_first``, updated
    in place.  ``records = (z, x, reference (qd, dqd), tau, delta, held, delivered, M(q), stage
    outputs, stage flags, joint stops, bound hits, running sums, running counts, running bound
    enforcements)`` get one row per recorded sample (every
    ``every``-th and the last, :func:`record_row`; ``M(q)`` only when ``record_inertia``, for the
    Lyapunov function of an adaptive controller).  ``tallies = (sums, counts, hits)`` accumulate at
    every sample, whatever is recorded: ``sums`` rows 0 int e^2 dt (trapezoid), 1 int tau^2 dt and
    2 int (delivered)^2 dt (held), 3 max |e|, 4 int ||e|| dt (column 0), 5 and 6 e^2 and ||e|| at the
    previous sample; ``counts`` how many samples each stage flag (and, last row, a joint stop) was set;
    ``hits`` the bound enforcements; each recorded row also keeps ``sums[:5]``, ``counts`` and
    ``hits`` as they stand at that sample (over samples 0 to k).  Errors are ``e = qd - q`` of the true plant state.

    Returns ``(k, code, index, value)``: ``k = -1`` when the samples completed, else the first sample
    where a signal (``code`` 0: the commanded torque, not finite; 1: q, 2: dq, 3: the controller
    state, not finite or beyond ``bound``) failed, with the entry's index and value.
    """
    (z_rec, x_rec, ref_rec, tau_rec, delta_rec, held_rec, applied_rec, m_rec, out_rec, flag_rec, stop_rec, hit_rec, run_rec,
     count_rec, hit_count_rec) = records
    sums, counts, hit_count = tallies
    z, x, s, a = state[0].copy(), state[1].copy(), state[2].copy(), state[3].copy()
    work = np.empty((5, z.shape[0]))  # the integrator's stages, once per call: the plant allocates nothing
    n = z_rec.shape[1] // 2  # z = (q, dq, w): w, an actuation's drivetrain states, after the joints
    n_flags = counts.shape[0] - 1
    hs = h / substeps
    for k in range(k_first, k_last + 1):
        tk = k * h
        row = record_row(k, n_samples, every)
        if row >= 0:
            z_rec[row] = z[:2 * n]
            x_rec[row] = x
            if record_inertia:
                m_rec[row] = inertia(plant_params, z[:n])  # the plant's M(q_k), for the Lyapunov function
        q_m, dq_m, s = measure(sense_params, s, z[:n], z[n:2 * n], h)
        qd, dqd, ddqd = reference(ref_params, tk)
        tau, dx = control(ctrl_params, x, tk, q_m, dq_m, qd, dqd, ddqd)
        for i in range(n):
            if not np.isfinite(tau[i]):
                return k, 0, i, tau[i]
        d = effectiveness_delta(eff_params, tk)
        held, a, outputs, flags = actuate(act_params, a, tk, 1.0 + d, tau, h)
        applied, _dw = drive(act_params, tk, 1.0 + d, held, z[:n], z[n:2 * n], z[2 * n:])  # the plant's torque at t_k
        e = qd - z[:n]
        e2 = e * e
        norm = np.sqrt(np.sum(e2))
        if k > 0:
            sums[0] += 0.5 * h * (sums[5] + e2)
            sums[4, 0] += 0.5 * h * (sums[6, 0] + norm)
        sums[5] = e2
        sums[6, 0] = norm
        sums[3] = np.maximum(sums[3], np.abs(e))
        counts[:n_flags] += flags
        if row >= 0:
            ref_rec[row, 0] = qd
            ref_rec[row, 1] = dqd
            tau_rec[row] = tau
            delta_rec[row] = d
            held_rec[row] = held
            applied_rec[row] = applied
            out_rec[row] = outputs
            flag_rec[row] = flags
            run_rec[row] = sums[:5]  # the integrals, peaks and counts over [0, t_k]: a truncation stays exact
        if row >= 0:
            count_rec[row] = counts
            hit_count_rec[row] = hit_count
        if k == n_samples:
            break
        sums[1] += h * tau * tau
        sums[2] += h * applied * applied
        x, hits = advance(ctrl_params, x, dx, h, n_bounded)
        hit_count += hits
        on_stop = np.zeros(n)
        for j in range(substeps):
            plant_step_into(tk + j * hs, z, hs, work, held, plant_params, eff_params, act_params)
            joints, on = limit(lim_params, z[:2 * n])
            z[:2 * n] = joints
            on_stop = np.maximum(on_stop, on)
        counts[n_flags] += on_stop
        following = record_row(k + 1, n_samples, every)
        if following >= 0:
            hit_rec[following] = hits
            stop_rec[following] = on_stop
        for code, part in ((1, z[:n]), (2, z[n:2 * n]), (3, x)):
            for i in range(part.shape[0]):
                if not abs(part[i]) <= bound:  # NaN fails too
                    return k + 1, code, i, part[i]
    state[0][:] = z
    state[1][:] = x
    state[2][:] = s
    state[3][:] = a
    return -1, -1, -1, 0.0


@_jit
def control_and_actuate(ctrl_params, x, t, q, dq, qd, dqd, ddqd, h, n_bounded, lam, act_params, a):
    """One sample of the controller and the actuation, as the loop computes it (for a real-time loop
    that calls it from Python): ``tau, x_next, bound hits, held input, actuation state, stage outputs,
    stage flags``."""
    tau, dx = control(ctrl_params, x, t, q, dq, qd, dqd, ddqd)
    x_next, hits = advance(ctrl_params, x, dx, h, n_bounded)
    held, a_next, outputs, flags = actuate(act_params, a, t, lam, tau, h)
    return tau, x_next, hits, held, a_next, outputs, flags
