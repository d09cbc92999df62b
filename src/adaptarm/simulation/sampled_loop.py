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

At each sample ``t_k = k h`` the loop records the plant and controller states, measures and
evaluates the reference; then come the two halves of the period, which the hardware runner and the
sim backend call too: :func:`sample_period` (the control law, ``Lambda(t_k) = I + delta(t_k)``, the
actuation, whose held input stays constant until ``t_{k+1}``: a zero-order hold, and the controller's
update by one sample) and :func:`integrate_period` (the plant over the period by RK4 sub-steps, the
actuation's ``drive`` giving the joint torque at each stage, with the joint limits enforced after
each sub-step).  An actuation may own continuous states of its own, ``w`` (a drivetrain: the motor's
angle and speed behind a gear's backlash): its ``drive`` kernel gives the joint torque and ``dw``, and
the loop integrates ``(q, dq, w)`` together in ``state.z`` (without one, ``drive`` is ``deliver`` and
``w`` is empty, which changes no arithmetic).  Nothing stateful is called from inside an integrator
stage.  The loop's arguments (parameters, schedule, state, records, tallies) are the named structures
of :mod:`adaptarm.simulation.loop_data`.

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

from adaptarm._kernel import borrow, matvec
from adaptarm.models.base import spd_solve
from adaptarm.simulation.integrators import rk4_into, rk4_into_for
from adaptarm.simulation.loop_data import Sample, Workspace

COMPILE = False  # the compiled engine's copy says True
CACHE = False

if COMPILE:
    import numba

    from adaptarm._kernel import enable_numba

    enable_numba()  # the components' kernels, callable from the code compiled below

    def _jit(fn):
        return numba.njit(cache=CACHE)(fn)
else:

    def _jit(fn):
        return fn


inertia = coriolis = gravity = friction = bias = forward_dynamics_into = reference = measure = control = advance = effectiveness_delta = actuate = deliver = drive = limit = regressor = controller_law = controller_advance = reference_into = controller_law_into = controller_advance_into = effectiveness_delta_into = deliver_into = measure_into = limit_into = regressor_into = actuate_into = inertia_into = None  # @components: bound by the engine

# The integrating half allocates nothing when every kernel it calls has an allocation-free form (the
# model's forward dynamics, the effectiveness, the actuation's torque, the joint limits) and the
# actuation has no drivetrain: the compiled engine then compiles it without numba's reference counting
# (``_nrt=False``), which otherwise costs more than its arithmetic.  An into-form that allocates all
# the same cannot be compiled so, and the loop is refused with that reason.
PLANT_WITHOUT_REFCOUNTS = (COMPILE and forward_dynamics_into is not None and effectiveness_delta_into is not None
                           and deliver_into is not None and limit_into is not None and drive is None)

# The same for the control law and its update, where the controller gives both in allocation-free form
# and its model an allocation-free regressor.
CONTROL_WITHOUT_REFCOUNTS = (COMPILE and controller_law_into is not None and controller_advance_into is not None
                             and regressor_into is not None)

# And the whole sampling half, where the effectiveness and the actuation's sample give them as well.
SAMPLE_WITHOUT_REFCOUNTS = CONTROL_WITHOUT_REFCOUNTS and effectiveness_delta_into is not None and actuate_into is not None


def _jit_uncounted(uncounted):
    if not uncounted:
        return _jit
    return lambda fn: numba.njit(cache=CACHE, _nrt=False)(fn)


_jit_plant = _jit_uncounted(PLANT_WITHOUT_REFCOUNTS)
_jit_control = _jit_uncounted(CONTROL_WITHOUT_REFCOUNTS)
_jit_sample = _jit_uncounted(SAMPLE_WITHOUT_REFCOUNTS)


@_jit
def control_by_kernels(ctrl_params, x, t, q, dq, qd, dqd, ddqd):
    """A kernel controller's law (``ctrl_params``: :class:`~.loop_data.ControlParameters`)."""
    return controller_law(ctrl_params.gains, x, qd - q, dqd - dq, regressor(ctrl_params.theta, qd, dqd, ddqd))


@_jit
def advance_by_kernels(ctrl_params, x, dx, h, n_bounded):
    return controller_advance(ctrl_params.gains, x, dx, h, n_bounded)


if COMPILE:
    control, advance = control_by_kernels, advance_by_kernels


# The allocation-free forms the loop calls: a component's own ``*_into`` kernel where it gives one
# (compiled engine), else its pure form with the result copied into the caller's arrays.


if COMPILE and regressor_into is not None:

    @_jit
    def regressor_columns(ctrl_params, q):
        """The columns of the controller model's regressor: the workspace's ``Yd`` is that wide."""
        return regressor(ctrl_params.theta, q, q, q).shape[1]

    @_jit_control
    def regressor_at(theta, qd, dqd, ddqd, y):
        regressor_into(theta, qd, dqd, ddqd, y)
        return y
else:

    @_jit
    def regressor_columns(ctrl_params, q):
        return 0  # no buffer: the regressor allocates its own (or the Python engine calls the method)

    @_jit
    def regressor_at(theta, qd, dqd, ddqd, y):
        return regressor(theta, qd, dqd, ddqd)


@_jit_control
def control_into_by_kernels(ctrl_params, x, t, q, dq, qd, dqd, ddqd, work):
    """The law by its allocation-free kernel, into ``work.tau``, ``work.dx`` (``work.errors``: e, de)."""
    e, de = work.errors[0], work.errors[1]
    for i in range(q.shape[0]):
        e[i] = qd[i] - q[i]
        de[i] = dqd[i] - dq[i]
    yd = regressor_at(ctrl_params.theta, qd, dqd, ddqd, work.regressor)
    controller_law_into(ctrl_params.gains, x, e, de, yd, work.tau, work.dx)


@_jit
def control_into_by_copy(ctrl_params, x, t, q, dq, qd, dqd, ddqd, work):
    """The law by its pure form, copied into ``work.tau``, ``work.dx``."""
    tau, dx = control(ctrl_params, x, t, q, dq, qd, dqd, ddqd)
    work.tau[:] = tau
    work.dx[:] = dx


@_jit_control
def advance_into_by_kernel(ctrl_params, x, h, n_bounded, work):
    controller_advance_into(ctrl_params.gains, x, work.dx, h, n_bounded, work.x_next, work.hits)


@_jit
def advance_into_by_copy(ctrl_params, x, h, n_bounded, work):
    x_next, hits = advance(ctrl_params, x, work.dx, h, n_bounded)
    work.x_next[:] = x_next
    work.hits[:] = hits


@_jit
def reference_by_copy(ref_params, t, qd, dqd, ddqd):
    qd_t, dqd_t, ddqd_t = reference(ref_params, t)
    qd[:] = qd_t
    dqd[:] = dqd_t
    ddqd[:] = ddqd_t


@_jit
def measure_by_copy(sensor_params, state, q, dq, h, q_m, dq_m):
    q_new, dq_new, state_next = measure(sensor_params, state, q, dq, h)
    q_m[:] = q_new
    dq_m[:] = dq_new
    return state_next


@_jit
def limit_by_copy(limit_params, z, on):
    joints, on_now = limit(limit_params, z)
    for i in range(z.shape[0]):
        z[i] = joints[i]
    on[:] = on_now


control_into = control_into_by_kernels if COMPILE and controller_law_into is not None else control_into_by_copy
measure_write = measure_into if COMPILE and measure_into is not None else measure_by_copy
limit_write = limit_into if COMPILE and limit_into is not None else limit_by_copy
advance_into = advance_into_by_kernel if COMPILE and controller_advance_into is not None else advance_into_by_copy
reference_write = reference_into if COMPILE and reference_into is not None else reference_by_copy


@_jit
def actuate_by_copy(act_params, a, t, lam, tau, h, held, a_next, outputs, flags):
    """The actuation's sample by its pure kernel, copied into the workspace's arrays."""
    held_t, a_t, outputs_t, flags_t = actuate(act_params, a, t, lam, tau, h)
    held[:] = held_t
    a_next[:] = a_t
    outputs[:] = outputs_t
    flags[:] = flags_t


actuate_write = actuate_into if COMPILE and actuate_into is not None else actuate_by_copy


@_jit
def inertia_by_copy(theta, q, out):
    out[:, :] = inertia(theta, q)


inertia_write = inertia_into if COMPILE and inertia_into is not None else inertia_by_copy


@_jit
def workspace(n, n_x, n_bounded, n_z, n_phi, n_a, n_outputs, n_flags):
    """A :class:`~.loop_data.Workspace` for ``n`` joints, a controller state of ``n_x`` (``n_bounded``
    of them bounded), a plant state of ``n_z``, a regressor of ``n_phi`` columns, and an actuation of
    ``n_a`` states, ``n_outputs`` stage outputs and ``n_flags`` flags."""
    return Workspace(np.empty(n), np.empty(n_x), np.empty(n_x), np.empty(n_bounded), np.empty((2, n)), np.empty(n),
                     np.empty(n), np.empty(n), np.empty((3, n)), np.empty((2, n)), np.empty((n, n_phi)),
                     np.empty((5, n_z)), np.empty((4, n)), np.empty(n), np.empty(n), np.empty(n_a),
                     np.empty((n_outputs, n)), np.empty((n_flags, n)))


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


HAS_DRIVETRAIN = drive is not None
if drive is None:
    drive = drive_from_deliver


@_jit
def delta_by_copy(eff_params, t, out):
    out[:] = effectiveness_delta(eff_params, t)


@_jit
def deliver_by_copy(act_params, t, lam, held, dq, out):
    out[:] = deliver(act_params, t, lam, held, dq)


delta_write = effectiveness_delta_into if COMPILE and effectiveness_delta_into is not None else delta_by_copy
deliver_write = deliver_into if COMPILE and deliver_into is not None else deliver_by_copy


@_jit_plant
def drive_by_deliver(act_params, t, lam, held, q, dq, w, torque):
    """The joint torque into ``torque`` for an actuation without drivetrain states; returns ``dw`` (empty)."""
    deliver_write(act_params, t, lam, held, dq, torque)
    return w


@_jit
def drive_by_copy(act_params, t, lam, held, q, dq, w, torque):
    """An actuation with drivetrain states: ``drive``'s torque copied into ``torque``; returns ``dw``."""
    joint_torque, dw = drive(act_params, t, lam, held, q, dq, w)
    torque[:] = joint_torque
    return dw


drive_write = drive_by_copy if HAS_DRIVETRAIN else drive_by_deliver


@_jit_plant
def effectiveness_into(eff_params, t, delta, lam):
    """``delta(t)`` and ``Lambda(t) = 1 + delta(t)`` (diagonals) into ``delta`` and ``lam``."""
    delta_write(eff_params, t, delta)
    for i in range(delta.shape[0]):
        lam[i] = 1.0 + delta[i]


@_jit_plant
def plant_rhs_into(t, z, out, held, stage, plant_params, eff_params, act_params):
    """``out = z' = (dq, M(q)^-1 (torque - C dq - G - F), dw)`` with the actuation's torque for the held
    input (``z = (q, dq, w)``, ``w`` the actuation's drivetrain states, usually none; ``stage``, ``(4, n)``:
    where delta, Lambda and the joint torque at ``t`` are written)."""
    n = held.shape[0]
    q, dq, w = z[:n], z[n:2 * n], z[2 * n:]
    lam, torque = stage[1], stage[2]
    effectiveness_into(eff_params, t, stage[0], lam)
    dw = drive_write(act_params, t, lam, held, q, dq, w, torque)
    for i in range(n):
        out[i] = dq[i]
    forward_dynamics_into(plant_params, q, dq, torque, out[n:2 * n])
    for i in range(dw.shape[0]):
        out[2 * n + i] = dw[i]


@_jit
def continuous_rhs(t, y, n, params):
    """Continuous mode's closed loop ``y' = f(t, y)``, ``y = (q, dq, x)``, for scipy's ``solve_ivp``:
    the law at the exact state, its torque delivered by the (ideal) actuation as it stands."""
    q, dq, x = y[:n], y[n:2 * n], y[2 * n:]
    qd, dqd, ddqd = reference(params.reference, t)
    tau, dx = control(params.control, x, t, q, dq, qd, dqd, ddqd)
    torque = deliver(params.actuation, t, 1.0 + effectiveness_delta(params.effectiveness, t), tau, dq)
    out = np.empty(y.shape[0])
    out[:n] = dq
    out[n:2 * n] = spd_solve(inertia(params.plant, q), torque - bias(params.plant, q, dq))
    out[2 * n:] = dx
    return out


# RK4 calling plant_rhs_into directly (a function passed as an argument value numba could not cache):
# ``plant_step_into(t, z, h, work, held, stage, plant_params, eff_params, act_params)`` advances z in place
plant_step_into = rk4_into_for(plant_rhs_into) if COMPILE else rk4_into(plant_rhs_into)


@_jit_sample
def sample_period_into(params, schedule, t, x, a, q, dq, qd, dqd, ddqd, work):
    """The sampling half of a period, at ``t = t_k``: the law at the measured ``(q, dq)`` and the
    reference, ``delta(t_k)``, the actuation (whose held input stays until ``t_{k+1}``) and the
    controller's update, into ``work`` (a :class:`~.loop_data.Workspace`): the torque, delta and
    Lambda, the held input, the actuation's next state, outputs and flags, the next controller state
    and its hits.  ``x`` and ``a`` are only read."""
    h = schedule.period
    control_into(params.control, x, t, q, dq, qd, dqd, ddqd, work)
    effectiveness_into(params.effectiveness, t, work.delta, work.lam)
    actuate_write(params.actuation, a, t, work.lam, work.tau, h, work.held, work.a_next, work.outputs, work.flags)
    advance_into(params.control, x, h, schedule.n_bounded, work)


@_jit
def actuation_rows(act_params, a, t, n, h):
    """How many stage outputs and flags the actuation gives (from its pure kernel, at zero torque)."""
    _, _, outputs, flags = actuate(act_params, a, t, np.ones(n), np.zeros(n), h)
    return outputs.shape[0], flags.shape[0]


@_jit
def sample_period(params, schedule, t, x, a, q, dq, qd, dqd, ddqd):
    """:func:`sample_period_into` with arrays of its own, returned as a :class:`~.loop_data.Sample`: the
    hardware runner and the sim backend's caller call this; nothing is changed in place.  (Its
    workspace's rows of stage outputs and flags are sized by one call of the actuation's pure kernel.)"""
    n = q.shape[0]
    n_outputs, n_flags = actuation_rows(params.actuation, a, t, n, schedule.period)
    work = workspace(n, x.shape[0], schedule.n_bounded, 0, regressor_columns(params.control, q), a.shape[0],
                     n_outputs, n_flags)
    sample_period_into(params, schedule, t, x, a, q, dq, qd, dqd, ddqd, work)
    return Sample(work.tau, work.delta, work.held, work.a_next, work.outputs, work.flags, work.x_next, work.hits)


@_jit_plant
def integrate_period_into(params, schedule, t, z, held, stages, stage, on_stop):
    """The integrating half, from ``t = t_k``: the plant ``z = (q, dq, w)`` over one period under the
    held input, by ``schedule.substeps`` RK4 steps with the joint limits enforced after each, in place
    (``stages``: the integrator's ``(5, len(z))`` work; ``stage``: ``(4, n)``, each stage's delta, Lambda,
    torque and stop flags).  ``on_stop``, per joint: 1 where it was on a stop."""
    n = held.shape[0]
    hs = schedule.period / schedule.substeps
    on_stop[:] = 0.0
    for j in range(schedule.substeps):
        plant_step_into(t + j * hs, z, hs, stages, held, stage, params.plant, params.effectiveness, params.actuation)
        on = stage[3]
        limit_write(params.limit, z[:2 * n], on)
        for i in range(n):
            on_stop[i] = max(on_stop[i], on[i])


@_jit
def integrate_period(params, schedule, t, z, held, work):
    """:func:`integrate_period_into` (``work``: the ``(5, len(z))`` stages); returns the stop flags."""
    n = held.shape[0]
    on_stop = np.empty(n)
    integrate_period_into(params, schedule, t, z, held, work, np.empty((4, n)), on_stop)
    return on_stop


@_jit
def record_row(k, n_samples, every):
    """The trace row of sample ``k``, or -1: every ``every``-th sample is recorded, and the last one."""
    if k % every == 0:
        return k // every
    if k == n_samples:
        return n_samples // every + 1
    return -1


@_jit
def loop(params, schedule, state, records, tallies, k_first, k_last):
    """Run samples ``k_first`` to ``k_last`` (inclusive) of a run of ``schedule.n_samples`` periods.

    ``params``, ``schedule``, ``state``, ``records`` and ``tallies`` are the named structures of
    :mod:`~adaptarm.simulation.loop_data`; ``state`` is updated in place.  ``records`` get one row per
    recorded sample (every ``record_every``-th and the last, :func:`record_row`; ``inertia`` only when
    ``record_inertia``); ``tallies`` accumulate at every sample, whatever is recorded (the integrals
    by the trapezoid rule, the torques' held over each period), and each recorded row keeps the
    running sums and counts as they stand at that sample (over samples 0 to k).  Errors are
    ``e = qd - q`` of the true plant state.

    Returns ``(k, signal, index, value)``: ``k = -1`` when the samples completed, else the first sample
    where ``signal`` (``"tau"``, the commanded torque, not finite; ``"q"``, ``"dq"`` or
    ``"controller state"``, not finite or beyond ``state_bound``, or for a controller state its entry of
    ``controller_bound``) failed, with the entry's index and value.
    """
    # Borrowed (not reference-counted) views of what outlives every use below: the caller's arguments,
    # and the plant, controller state and work arrays this call allocates, whose owners are kept to the end.
    params, records, tallies = borrow(params), borrow(records), borrow(tallies)
    sums, counts, hit_count = tallies
    z_owned, x_owned, a_owned = state.z.copy(), state.x.copy(), state.a.copy()
    z, x, s, a = borrow(z_owned), borrow(x_owned), state.s.copy(), borrow(a_owned)
    n = records.z.shape[1] // 2  # z = (q, dq, w): w, an actuation's drivetrain states, after the joints
    work_owned = workspace(n, x.shape[0], schedule.n_bounded, z.shape[0], regressor_columns(params.control, z[:n]),
                           a.shape[0], records.outputs.shape[1], records.flags.shape[1])
    work = borrow(work_owned)
    qd, dqd, ddqd = work.reference[0], work.reference[1], work.reference[2]
    n_flags = counts.shape[0] - 1
    h, n_samples, every, bound = schedule.period, schedule.n_samples, schedule.record_every, schedule.state_bound
    for k in range(k_first, k_last + 1):
        tk = k * h
        row = record_row(k, n_samples, every)
        if row >= 0:
            records.z[row] = z[:2 * n]
            records.x[row] = x
            if schedule.record_inertia:
                inertia_write(params.plant, z[:n], records.inertia[row])  # the plant's M(q_k), for the Lyapunov function
        q_m, dq_m = work.measured[0], work.measured[1]
        s = measure_write(params.measure, s, z[:n], z[n:2 * n], h, q_m, dq_m)
        reference_write(params.reference, tk, qd, dqd, ddqd)
        sample_period_into(params, schedule, tk, x, a, q_m, dq_m, qd, dqd, ddqd, work)
        tau = work.tau
        for i in range(n):
            value = tau[i]  # read before the branch: a return frees the owners of the borrowed arrays
            if not np.isfinite(value):
                return k, "tau", i, value
        for i in range(a.shape[0]):
            a[i] = work.a_next[i]
        applied, held, flags = work.applied, work.held, work.flags
        drive_write(params.actuation, tk, work.lam, held, z[:n], z[n:2 * n], z[2 * n:], applied)  # at t_k
        e2sum = 0.0
        for i in range(n):
            e = qd[i] - z[i]
            e2sum += e * e
            if k > 0:
                sums[0, i] += 0.5 * h * (sums[5, i] + e * e)
            sums[5, i] = e * e
            sums[3, i] = max(sums[3, i], abs(e))
        norm = np.sqrt(e2sum)
        if k > 0:
            sums[4, 0] += 0.5 * h * (sums[6, 0] + norm)
        sums[6, 0] = norm
        for j in range(n_flags):
            for i in range(n):
                counts[j, i] += flags[j, i]
        if row >= 0:
            records.reference[row, 0] = qd
            records.reference[row, 1] = dqd
            records.tau[row] = tau
            records.delta[row] = work.delta
            records.held[row] = held
            records.delivered[row] = applied
            records.outputs[row] = work.outputs
            records.flags[row] = flags
            records.running[row] = sums[:5]  # the integrals, peaks and counts over [0, t_k]: a truncation stays exact
            records.running_counts[row] = counts
            records.running_hits[row] = hit_count
        if k == n_samples:
            break
        for i in range(n):
            sums[1, i] += h * tau[i] * tau[i]
            sums[2, i] += h * applied[i] * applied[i]
        for i in range(x.shape[0]):
            x[i] = work.x_next[i]  # a copy: x_next is the workspace's, written again at the next sample
        hits = work.hits
        for i in range(hit_count.shape[0]):
            hit_count[i] += hits[i]
        on_stop = work.on_stop
        integrate_period_into(params, schedule, tk, z, held, work.stages, work.stage, on_stop)
        for i in range(n):
            counts[n_flags, i] += on_stop[i]
        following = record_row(k + 1, n_samples, every)
        if following >= 0:
            records.bound_hits[following] = hits
            records.joint_stops[following] = on_stop
        for i in range(n):
            value = z[i]
            if not abs(value) <= bound:  # NaN fails too
                return k + 1, "q", i, value
        for i in range(n):
            value = z[n + i]
            if not abs(value) <= bound:
                return k + 1, "dq", i, value
        x_bound = schedule.controller_bound
        for i in range(x.shape[0]):
            value = x[i]
            if not np.isfinite(value) or abs(value) > (x_bound[i] if i < x_bound.shape[0] else bound):
                return k + 1, "controller state", i, value
    state.z[:] = z_owned  # the owners, used last: alive for as long as their borrowed views
    state.x[:] = x_owned
    state.s[:] = s
    state.a[:] = a_owned
    work_owned.stages[0, 0] = 0.0
    return -1, "", -1, 0.0
