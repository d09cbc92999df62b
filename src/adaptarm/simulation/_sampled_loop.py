"""The compiled sampled-data loop (template of the compiled engine; not imported directly).

:mod:`adaptarm.simulation.compiled` writes this file, with the placeholder line below replaced by
imports of one plant's model kernels and the controller's regressor, into the on-disk cache as a
module of its own, so that numba can cache its machine code across processes (``cache=True`` needs
module-level functions whose globals are importable).  The loop is keyed by the kernels' identity and
the sources it depends on, never by parameter values, so a change of gains or deficiencies reuses it.
It calls the same kernels as the Python loop of :mod:`adaptarm.simulation.simulator`, whose results
it reproduces to round-off (tested).
"""

import numba
import numpy as np

from adaptarm.actuators import chain as CH
from adaptarm.models.base import spd_solve
from adaptarm.simulation import plant as PL
from adaptarm.simulation.integrators import rk4_step_for

CACHE = False
inertia = coriolis = gravity = friction = regressor = controller_law = controller_advance = trajectory_evaluate = effectiveness_delta = None  # @kernels: replaced by the generated imports


@numba.njit(cache=CACHE)
def plant_rhs(t, z, held, theta, eff_params, pwm, motor):
    n = z.shape[0] // 2
    q, dq = z[:n], z[n:]
    if pwm:
        applied = CH.motor_torque(held, dq, motor[0], motor[1][0], motor[1][1], motor[1][2], motor[1][3])
    else:
        applied = (1.0 + effectiveness_delta(eff_params, t)) * held
    rhs = applied - coriolis(theta, q, dq) @ dq - gravity(theta, q) - friction(theta, dq)
    out = np.empty(2 * n)
    out[:n] = dq
    out[n:] = spd_solve(inertia(theta, q), rhs)
    return out

plant_step = rk4_step_for(plant_rhs)  # RK4 calling plant_rhs directly, so numba can cache the loop


@numba.njit(cache=CACHE)
def loop(theta, theta_ctrl, z0, x0, n_samples, h, substeps, traj_params, eff_params,
         ctrl_params, n_bounded, bound, pwm, conv, motor, pwm_limit, pwm_rate, duty0, q_step, has_limits, q_lo, q_hi):
    n = z0.shape[0] // 2
    nx = x0.shape[0]
    z_rec = np.empty((n_samples + 1, 2 * n))
    x_rec = np.empty((n_samples + 1, nx))
    tau_rec = np.empty((n_samples + 1, n))
    held_rec = np.empty((n_samples + 1, n))
    applied_rec = np.empty((n_samples + 1, n))
    flags = np.zeros((n_samples + 1, 2, n))
    stops = np.zeros((n_samples + 1, n))
    hits = np.zeros((n_samples + 1, n_bounded))
    z = z0.copy()
    x = x0.copy()
    duty = duty0.copy()
    hs = h / substeps
    for k in range(n_samples + 1):
        tk = k * h
        z_rec[k] = z
        x_rec[k] = x
        q_m = PL.quantise(z[:n], q_step)
        qd, dqd, ddqd = trajectory_evaluate(traj_params, tk)
        yd = regressor(theta_ctrl, qd, dqd, ddqd)  # the controller's model, not the plant's
        tau, dx = controller_law(ctrl_params, x, qd - q_m, dqd - z[n:], yd)
        if not np.all(np.isfinite(tau)):
            return z_rec, x_rec, tau_rec, held_rec, applied_rec, flags, stops, hits, k, 0, np.nan
        tau_rec[k] = tau
        if pwm:
            lam = 1.0 + effectiveness_delta(eff_params, tk)
            u = CH.linear_duty(lam * tau, conv[0], conv[1], conv[2][0], conv[2][1], conv[2][2])
            u, flags[k, 0] = CH.saturate(u, pwm_limit)
            duty, flags[k, 1] = CH.rate_limit(duty, u, pwm_rate * h)
            held = duty.copy()
        else:
            held = tau
        held_rec[k] = held
        # the torque the plant receives at the sample instant, as its right-hand side computes it
        if pwm:
            applied_rec[k] = CH.motor_torque(held, z[n:], motor[0], motor[1][0], motor[1][1], motor[1][2], motor[1][3])
        else:
            applied_rec[k] = (1.0 + effectiveness_delta(eff_params, tk)) * held
        if k == n_samples:
            break
        x, hits[k + 1] = controller_advance(ctrl_params, x, dx, h, n_bounded)
        for j in range(substeps):
            z = plant_step(tk + j * hs, z, hs, held, theta, eff_params, pwm, motor)
            if has_limits:
                z, on = PL.joint_stops(z, q_lo, q_hi)
                stops[k + 1] = np.maximum(stops[k + 1], on)
        for code, part in ((1, z[:n]), (2, z[n:]), (3, x)):
            if part.shape[0] > 0:
                peak = np.max(np.abs(part))
                if not peak <= bound:  # NaN fails too
                    return z_rec, x_rec, tau_rec, held_rec, applied_rec, flags, stops, hits, k + 1, code, peak
    return z_rec, x_rec, tau_rec, held_rec, applied_rec, flags, stops, hits, -1, -1, 0.0


@numba.njit(cache=CACHE)
def inertia_many(theta, qs):
    """M(q) at every recorded sample (result assembly: the Lyapunov function), the plant's own kernel."""
    n = qs.shape[1]
    out = np.empty((qs.shape[0], n, n))
    for k in range(qs.shape[0]):
        out[k] = inertia(theta, qs[k])
    return out


@numba.njit(cache=CACHE)
def controller_step(theta_ctrl, ctrl_params, x, q, dq, qd, dqd, ddqd, h, n_bounded):
    """One sample of the controller alone, as the loop computes it: torque, next state, bound hits
    (for a real-time loop that calls the compiled law from Python every sample)."""
    yd = regressor(theta_ctrl, qd, dqd, ddqd)
    tau, dx = controller_law(ctrl_params, x, qd - q, dqd - dq, yd)
    x_next, hits = controller_advance(ctrl_params, x, dx, h, n_bounded)
    return tau, x_next, hits


@numba.njit(cache=CACHE)
def controller_pwm_step(theta_ctrl, ctrl_params, x, q, dq, qd, dqd, ddqd, h, n_bounded, lam, conv, pwm_limit,
                        pwm_rate, duty):
    """:func:`controller_step` followed by the PWM chain as the loop applies it (Lambda, linear
    torque-to-PWM, saturation, rate limiter): torque, next state, hits, held duty, stage flags."""
    tau, x_next, hits = controller_step(theta_ctrl, ctrl_params, x, q, dq, qd, dqd, ddqd, h, n_bounded)
    u = CH.linear_duty(lam * tau, conv[0], conv[1], conv[2][0], conv[2][1], conv[2][2])
    flags = np.zeros((2, q.shape[0]))
    u, flags[0] = CH.saturate(u, pwm_limit)
    held, flags[1] = CH.rate_limit(duty, u, pwm_rate * h)
    return tau, x_next, hits, held, flags
