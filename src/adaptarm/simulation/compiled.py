"""Compiled (numba) sampled-data engine.

The loop below is the sampled-data loop of :mod:`adaptarm.simulation.simulator` compiled with numba.
It calls the *same* kernels: the model's :class:`~adaptarm.models.base.ModelKernels`,
:func:`~adaptarm.laws.kernels.adaptive_law`, the bounded updates, :func:`smooth_sine_kernel` and
:func:`rk4_step`; only the loop bookkeeping is written here, and the test-suite checks that both
engines agree to round-off.  Supported: adaptive controllers (SAC, BAC, PAC), smooth-sine
trajectories, constant or step effectiveness; anything else runs on the Python engine.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from .._kernel import HAVE_NUMBA
from ..actuators.effectiveness import ConstantEffectiveness, Effectiveness, StepFault
from ..errors import SimulationDiverged
from ..laws import kernels as K
from ..laws.controllers import BAC, PAC, AdaptiveController, Controller
from ..models.base import KernelModel, ModelKernels
from ..trajectories.trajectories import SmoothSine, Trajectory, smooth_sine_kernel
from .integrators import rk4_step

_SIGNALS = ("tau", "q", "dq", "controller state")


def supports(controller: Controller, trajectory: Trajectory, effectiveness: Effectiveness) -> str | None:
    """None if the compiled engine can run this combination, else the reason it cannot."""
    if not HAVE_NUMBA:
        return "numba is not installed (pip install 'adaptarm[fast]')"
    if not isinstance(controller, AdaptiveController):
        return f"controller {controller.name!r} is not an adaptive controller"
    if not isinstance(trajectory, SmoothSine):
        return "only SmoothSine trajectories are compiled"
    if not isinstance(effectiveness, (ConstantEffectiveness, StepFault)):
        return "only constant or step effectiveness is compiled"
    return None


@lru_cache(maxsize=16)
def _compile(kernels: ModelKernels) -> Any:
    """Compile the loop for one model's kernels (once per process; about 15 s on a laptop core)."""
    import numba

    inertia, coriolis, gravity, friction, regressor = (
        kernels.inertia, kernels.coriolis, kernels.gravity, kernels.friction, kernels.regressor,
    )

    @numba.njit
    def plant_rhs(t, z, tau, theta, before, after, t_fault):
        n = before.shape[0]
        q, dq = z[:n], z[n:]
        lam = 1.0 + (after if t >= t_fault else before)
        applied = lam * tau
        rhs = applied - coriolis(theta, q, dq) @ dq - gravity(theta, q) - friction(theta, dq)
        out = np.empty(2 * n)
        out[:n] = dq
        out[n:] = np.linalg.solve(inertia(theta, q), rhs)
        return out

    @numba.njit
    def loop(theta, z0, x0, n_samples, h, substeps, amp, omega, c, offset, before, after, t_fault,
             mu, kr, kn, rho0, rho1, gamma_phi, gamma_delta, lower, upper, eps, estimator, sign, bound):
        n = before.shape[0]
        nx = x0.shape[0]
        z_rec = np.empty((n_samples + 1, 2 * n))
        x_rec = np.empty((n_samples + 1, nx))
        tau_rec = np.empty((n_samples + 1, n))
        hits = np.zeros((n_samples + 1, n))
        z = z0.copy()
        x = x0.copy()
        hs = h / substeps
        for k in range(n_samples + 1):
            tk = k * h
            z_rec[k] = z
            x_rec[k] = x
            qd, dqd, ddqd = smooth_sine_kernel(tk, amp, omega, c, offset)
            yd = regressor(theta, qd, dqd, ddqd)
            tau, dx, _ = K.adaptive_law(x, qd - z[:n], dqd - z[n:], yd, mu, kr, kn, rho0, rho1, gamma_phi,
                                        gamma_delta, lower, upper, eps, estimator, sign)
            if not np.all(np.isfinite(tau)):
                return z_rec, x_rec, tau_rec, hits, k, 0, np.nan
            tau_rec[k] = tau
            if k == n_samples:
                break
            if estimator == K.ESTIMATOR_BOUND:
                x, hits[k + 1] = K.logistic_euler_step(x, dx, h, nx - n, lower, upper)
            elif estimator == K.ESTIMATOR_PROJECTION:
                x, hits[k + 1] = K.clipped_euler_step(x, dx, h, nx - n, lower, upper)
            else:
                x = x + h * dx
            for j in range(substeps):
                z = rk4_step(plant_rhs, tk + j * hs, z, hs, tau, theta, before, after, t_fault)
            for code, part in ((1, z[:n]), (2, z[n:]), (3, x)):
                if part.shape[0] > 0:
                    peak = np.max(np.abs(part))
                    if not peak <= bound:  # NaN fails too
                        return z_rec, x_rec, tau_rec, hits, k + 1, code, peak
        return z_rec, x_rec, tau_rec, hits, -1, -1, 0.0

    return loop


def run_sampled_compiled(
    model: KernelModel, ctrl: AdaptiveController, traj: SmoothSine, lam: Effectiveness,
    q0: np.ndarray, dq0: np.ndarray, opts: Any,
) -> tuple[np.ndarray, ...]:
    """Same outputs as the Python sampled loop: ``t, z, x, tau, hits``."""
    n = model.n_joints
    if isinstance(lam, StepFault):
        before, after, t_fault = lam.before, lam.after, lam.t_fault
    else:
        before = after = lam.delta(0.0)
        t_fault = np.inf
    loop = _compile(model.kernels)
    estimator = ctrl.estimator
    z_rec, x_rec, tau_rec, hits, bad_k, code, peak = loop(
        model.theta, np.concatenate((q0, dq0)), ctrl.init(), opts.n_samples, opts.period, opts.substeps,
        traj.amplitude, traj.omega, traj.c, traj.offset, before, after, float(t_fault),
        ctrl.mu, ctrl.kr, ctrl.kn, ctrl.rho0, ctrl.rho1, ctrl.gamma_phi, ctrl.gamma_delta,
        ctrl.lower, ctrl.upper, ctrl.eps, estimator, ctrl.sign, opts.state_bound,
    )
    t = np.arange(opts.n_samples + 1) * opts.period
    if bad_k >= 0:
        raise SimulationDiverged(float(t[bad_k]), _SIGNALS[code], float(peak), opts.state_bound)
    if not isinstance(ctrl, (BAC, PAC)):
        hits = np.zeros((t.shape[0], 0))
    return t, z_rec, x_rec, tau_rec, hits
