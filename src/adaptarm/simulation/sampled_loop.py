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
``inertia`` ... ``friction``  the model's kernels ``(theta, ...)``                       plant
``limit``                     ``(params, z) -> (z, on_stop)``                            joint limits
============================  =========================================================  ==========

At each sample ``t_k = k h`` it records the plant and controller states, measures, evaluates the
reference and the control law, evaluates ``Lambda(t_k) = I + delta(t_k)`` and passes the torque
through the actuation, whose held input stays constant until ``t_{k+1}`` (zero-order hold); the
controller state then advances by one sample and the plant is integrated over the period by RK4
sub-steps (the actuation's ``deliver`` gives the joint torque at each stage), with the joint limits
enforced after each sub-step.  Nothing stateful is called from inside an integrator stage.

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
from adaptarm.simulation.integrators import rk4, rk4_step_for

COMPILE = False  # the compiled engine's copy says True
CACHE = False

if COMPILE:
    import numba

    def _jit(fn):
        return numba.njit(cache=CACHE)(fn)
else:

    def _jit(fn):
        return fn


inertia = coriolis = gravity = friction = reference = measure = control = advance = effectiveness_delta = actuate = deliver = limit = regressor = controller_law = controller_advance = None  # @components: bound by the engine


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
def plant_rhs(t, z, held, plant_params, eff_params, act_params):
    """``z' = (dq, M(q)^-1 (torque - C dq - G - F))`` with the actuation's torque for the held input."""
    n = z.shape[0] // 2
    q, dq = z[:n], z[n:]
    torque = deliver(act_params, t, 1.0 + effectiveness_delta(eff_params, t), held, dq)
    out = np.empty(2 * n)
    out[:n] = dq
    out[n:] = spd_solve(inertia(plant_params, q),
                        torque - matvec(coriolis(plant_params, q, dq), dq) - gravity(plant_params, q) - friction(plant_params, dq))
    return out


# RK4 calling plant_rhs directly (a function passed as an argument value numba could not cache)
plant_step = rk4_step_for(plant_rhs) if COMPILE else rk4(plant_rhs)


@_jit
def loop(plant_params, z0, ref_params, sense_params, s0, ctrl_params, x0, n_bounded, eff_params, act_params, a0,
         n_outputs, n_flags, lim_params, n_samples, h, substeps, bound, record_inertia):
    """Run ``n_samples`` periods of ``h``.

    Returns the records ``(z, x, reference (qd, dqd), tau, delta, held, delivered, M(q), stage
    outputs, stage flags, joint stops, bound hits)``, one row per sample (``M(q)`` only when
    ``record_inertia``, for the Lyapunov function of an adaptive controller), and ``(k, code, value)``:
    ``k = -1`` when the run completed, else the first sample where a signal (``code`` 0: the
    commanded torque, not finite; 1: q, 2: dq, 3: the controller state, not finite or beyond
    ``bound``) failed, with the offending value.
    """
    n = z0.shape[0] // 2
    size = n_samples + 1
    z_rec = np.empty((size, 2 * n))
    x_rec = np.empty((size, x0.shape[0]))
    ref_rec = np.empty((size, 2, n))
    tau_rec = np.empty((size, n))
    delta_rec = np.empty((size, n))
    held_rec = np.empty((size, n))
    applied_rec = np.empty((size, n))
    m_rec = np.empty((size if record_inertia else 0, n, n))
    out_rec = np.zeros((size, n_outputs, n))
    flag_rec = np.zeros((size, n_flags, n))
    stop_rec = np.zeros((size, n))
    hit_rec = np.zeros((size, n_bounded))
    records = (z_rec, x_rec, ref_rec, tau_rec, delta_rec, held_rec, applied_rec, m_rec, out_rec, flag_rec, stop_rec,
               hit_rec)
    z, x, s, a = z0.copy(), x0.copy(), s0.copy(), a0.copy()
    hs = h / substeps
    for k in range(size):
        tk = k * h
        z_rec[k] = z
        x_rec[k] = x
        if record_inertia:
            m_rec[k] = inertia(plant_params, z[:n])  # the plant's M(q_k), for the Lyapunov function
        q_m, dq_m, s = measure(sense_params, s, z[:n], z[n:], h)
        qd, dqd, ddqd = reference(ref_params, tk)
        ref_rec[k, 0] = qd
        ref_rec[k, 1] = dqd
        tau, dx = control(ctrl_params, x, tk, q_m, dq_m, qd, dqd, ddqd)
        for value in tau:
            if not np.isfinite(value):
                return records, k, 0, value
        tau_rec[k] = tau
        d = effectiveness_delta(eff_params, tk)
        delta_rec[k] = d
        held, a, out_rec[k], flag_rec[k] = actuate(act_params, a, tk, 1.0 + d, tau, h)
        held_rec[k] = held
        applied_rec[k] = deliver(act_params, tk, 1.0 + d, held, z[n:])  # what the plant receives at t_k
        if k == n_samples:
            break
        x, hit_rec[k + 1] = advance(ctrl_params, x, dx, h, n_bounded)
        for j in range(substeps):
            z = plant_step(tk + j * hs, z, hs, held, plant_params, eff_params, act_params)
            z, on = limit(lim_params, z)
            stop_rec[k + 1] = np.maximum(stop_rec[k + 1], on)
        for code, part in ((1, z[:n]), (2, z[n:]), (3, x)):
            if part.shape[0] > 0:
                peak = np.max(np.abs(part))
                if not peak <= bound:  # NaN fails too
                    return records, k + 1, code, peak
    return records, -1, -1, 0.0


@_jit
def control_and_actuate(ctrl_params, x, t, q, dq, qd, dqd, ddqd, h, n_bounded, lam, act_params, a):
    """One sample of the controller and the actuation, as the loop computes it (for a real-time loop
    that calls it from Python): ``tau, x_next, bound hits, held input, actuation state, stage outputs,
    stage flags``."""
    tau, dx = control(ctrl_params, x, t, q, dq, qd, dqd, ddqd)
    x_next, hits = advance(ctrl_params, x, dx, h, n_bounded)
    held, a_next, outputs, flags = actuate(act_params, a, t, lam, tau, h)
    return tau, x_next, hits, held, a_next, outputs, flags
