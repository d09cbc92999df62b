"""Compiled (numba) sampled-data engine.

The loop below is the sampled-data loop of :mod:`adaptarm.simulation.simulator` compiled with numba.
It calls the *same* kernels: the model's :class:`~adaptarm.models.base.ModelKernels`,
:func:`~adaptarm.laws.kernels.adaptive_law`, the bounded updates, :func:`smooth_sine_kernel`,
:func:`rk4_step`, the actuator-stage kernels of :mod:`adaptarm.actuators.chain` and the plant kernels
of :mod:`adaptarm.simulation.plant`; only the loop bookkeeping is written here, and the test-suite
checks that both engines agree to round-off.  Supported: adaptive controllers (SAC, BAC, PAC),
smooth-sine trajectories, constant or step effectiveness, the ideal actuator or the PWM chain with
the linear torque-to-PWM law, encoder quantisation with the speed channel, joint limits.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from .._kernel import HAVE_NUMBA
from ..actuators import chain as CH
from ..actuators.effectiveness import ConstantEffectiveness, Effectiveness, StepFault
from ..errors import SimulationDiverged
from ..laws import kernels as K
from ..laws.controllers import BAC, PAC, AdaptiveController, Controller
from ..models.base import KernelModel, ModelKernels
from ..trajectories.trajectories import SmoothSine, Trajectory, smooth_sine_kernel
from . import plant as PL
from .integrators import rk4_step

_SIGNALS = ("tau", "q", "dq", "controller state")


def supports(
    controller: Controller, trajectory: Trajectory, actuation: Any, sensor: Any = None, limits: Any = None
) -> str | None:
    """None if the compiled engine can run this combination, else the reason it cannot."""
    if not HAVE_NUMBA:
        return "numba is not installed (pip install 'adaptarm[fast]')"
    if not isinstance(controller, AdaptiveController):
        return f"controller {controller.name!r} is not an adaptive controller"
    if not isinstance(trajectory, SmoothSine):
        return "only SmoothSine trajectories are compiled"
    if not isinstance(actuation.effectiveness, (ConstantEffectiveness, StepFault)):
        return "only constant or step effectiveness is compiled"
    if isinstance(actuation, CH.PWMActuation) and not isinstance(actuation.conversion, CH.LinearTorqueToPWM):
        return "only the linear torque-to-PWM law is compiled"
    if not isinstance(actuation, (CH.IdealActuation, CH.PWMActuation)):
        return f"actuation {type(actuation).__name__} is not compiled"
    if sensor is not None and sensor.velocity != "speed":
        return "only the speed-channel velocity is compiled"
    return None


@lru_cache(maxsize=16)
def _compile(kernels: ModelKernels, regressor: Any) -> Any:
    """Compile the loop for one plant's kernels and the controller's regressor (once per process;
    about 15-20 s on one core)."""
    import numba

    inertia, coriolis, gravity, friction = kernels.inertia, kernels.coriolis, kernels.gravity, kernels.friction

    @numba.njit
    def plant_rhs(t, z, held, theta, before, after, t_fault, pwm, motor):
        n = before.shape[0]
        q, dq = z[:n], z[n:]
        if pwm:
            applied = CH.motor_torque(held, dq, motor[0], motor[1][0], motor[1][1], motor[1][2], motor[1][3])
        else:
            applied = (1.0 + (after if t >= t_fault else before)) * held
        rhs = applied - coriolis(theta, q, dq) @ dq - gravity(theta, q) - friction(theta, dq)
        out = np.empty(2 * n)
        out[:n] = dq
        out[n:] = np.linalg.solve(inertia(theta, q), rhs)
        return out

    @numba.njit
    def loop(theta, theta_ctrl, z0, x0, n_samples, h, substeps, amp, omega, c, offset, before, after, t_fault,
             mu, kr, kn, rho0, rho1, gamma_phi, gamma_delta, lower, upper, eps, estimator, sign, bound,
             pwm, conv, motor, pwm_limit, pwm_rate, duty0, q_step, has_limits, q_lo, q_hi):
        n = before.shape[0]
        nx = x0.shape[0]
        z_rec = np.empty((n_samples + 1, 2 * n))
        x_rec = np.empty((n_samples + 1, nx))
        tau_rec = np.empty((n_samples + 1, n))
        held_rec = np.empty((n_samples + 1, n))
        flags = np.zeros((n_samples + 1, 2, n))
        stops = np.zeros((n_samples + 1, n))
        hits = np.zeros((n_samples + 1, n))
        z = z0.copy()
        x = x0.copy()
        duty = duty0.copy()
        hs = h / substeps
        for k in range(n_samples + 1):
            tk = k * h
            z_rec[k] = z
            x_rec[k] = x
            q_m = PL.quantise(z[:n], q_step)
            qd, dqd, ddqd = smooth_sine_kernel(tk, amp, omega, c, offset)
            yd = regressor(theta_ctrl, qd, dqd, ddqd)  # the controller's model, not the plant's
            tau, dx, _ = K.adaptive_law(x, qd - q_m, dqd - z[n:], yd, mu, kr, kn, rho0, rho1, gamma_phi,
                                        gamma_delta, lower, upper, eps, estimator, sign)
            if not np.all(np.isfinite(tau)):
                return z_rec, x_rec, tau_rec, held_rec, flags, stops, hits, k, 0, np.nan
            tau_rec[k] = tau
            if pwm:
                lam = 1.0 + (after if tk >= t_fault else before)
                u = CH.linear_duty(lam * tau, conv[0], conv[1], conv[2][0], conv[2][1], conv[2][2])
                u, flags[k, 0] = CH.saturate(u, pwm_limit)
                duty, flags[k, 1] = CH.rate_limit(duty, u, pwm_rate * h)
                held = duty.copy()
            else:
                held = tau
            held_rec[k] = held
            if k == n_samples:
                break
            if estimator == K.ESTIMATOR_PROJECTION:
                x, hits[k + 1] = K.clipped_euler_step(x, dx, h, nx - n, lower, upper)
            else:
                x = x + h * dx
            for j in range(substeps):
                z = rk4_step(plant_rhs, tk + j * hs, z, hs, held, theta, before, after, t_fault, pwm, motor)
                if has_limits:
                    z, on = PL.joint_stops(z, q_lo, q_hi)
                    stops[k + 1] = np.maximum(stops[k + 1], on)
            for code, part in ((1, z[:n]), (2, z[n:]), (3, x)):
                if part.shape[0] > 0:
                    peak = np.max(np.abs(part))
                    if not peak <= bound:  # NaN fails too
                        return z_rec, x_rec, tau_rec, held_rec, flags, stops, hits, k + 1, code, peak
        return z_rec, x_rec, tau_rec, held_rec, flags, stops, hits, -1, -1, 0.0

    return loop


def run_sampled_compiled(
    model: KernelModel, ctrl: AdaptiveController, traj: SmoothSine, act: Any,
    q0: np.ndarray, dq0: np.ndarray, opts: Any, sensor: Any = None, limits: Any = None,
) -> tuple[np.ndarray, ...]:
    """Same outputs as the Python sampled loop: ``t, z, x, tau, held, flags, stops, hits``."""
    n = model.n_joints
    lam: Effectiveness = act.effectiveness
    if isinstance(lam, StepFault):
        before, after, t_fault = lam.before, lam.after, lam.t_fault
    else:
        before = after = lam.delta(0.0)
        t_fault = np.inf
    pwm = isinstance(act, CH.PWMActuation)
    ones = np.ones(n)
    if pwm:
        cv, mo = act.conversion, act.motor
        conv = (cv.scale, cv.servos, np.array([cv.kt, cv.resistance, cv.supply]))
        motor = (np.asarray(mo.servos, float), np.array([mo.kt, mo.resistance, mo.supply, mo.effective_ke]))
        pwm_limit = act.saturation.limit if act.saturation.enabled else np.inf
        pwm_rate = act.rate_limiter.rate if act.rate_limiter.enabled else np.inf
        duty0 = act.init()
    else:
        conv = (ones, ones, np.ones(3))
        motor = (ones, np.array([1.0, 1.0, 1.0, 0.0]))
        pwm_limit, pwm_rate, duty0 = np.inf, np.inf, np.zeros(n)
    loop = _compile(model.kernels, ctrl.model.kernels.regressor)
    lo = limits.lower if limits is not None else np.full(n, -np.inf)
    hi = limits.upper if limits is not None else np.full(n, np.inf)
    (z_rec, x_rec, tau_rec, held_rec, flags, stops, hits, bad_k, code, peak) = loop(
        model.theta, ctrl.model.theta, np.concatenate((q0, dq0)), ctrl.init(), opts.n_samples, opts.period, opts.substeps,
        traj.amplitude, traj.omega, traj.c, traj.offset, before, after, float(t_fault),
        ctrl.mu, ctrl.kr, ctrl.kn, ctrl.rho0, ctrl.rho1, ctrl.gamma_phi, ctrl.gamma_delta,
        ctrl.lower, ctrl.upper, ctrl.eps, ctrl.estimator, ctrl.sign, opts.state_bound,
        pwm, conv, motor, float(pwm_limit), float(pwm_rate), duty0,
        sensor.step if sensor is not None else 0.0, limits is not None, lo, hi,
    )
    t = np.arange(opts.n_samples + 1) * opts.period
    if bad_k >= 0:
        raise SimulationDiverged(float(t[bad_k]), _SIGNALS[code], float(peak), opts.state_bound)
    if not isinstance(ctrl, (BAC, PAC)):
        hits = np.zeros((t.shape[0], 0))
    flags = flags if pwm else np.zeros((t.shape[0], 0, n))
    return t, z_rec, x_rec, tau_rec, held_rec, flags, stops, hits
