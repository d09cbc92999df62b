"""Lyapunov analysis along simulated runs: numerical dV/dt against the closed forms of the proofs."""

import numpy as np
import pytest

from adaptarm.actuators import ConstantEffectiveness
from adaptarm.analysis.lyapunov import lyapunov_rate_closed_form
from adaptarm.laws import BAC, PAC, SAC
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.trajectories import thesis_ch4_trajectory

from .conftest import CH4_BOUNDS, CH4_GAINS

DELTA = np.array([-0.75, -0.75])


def rates_along_run(arm, ctrl, h=1e-4, count=60, t_final=4.0):
    """(numerical dV/dt, closed form (3.42), sum dtilde r tau, sum delta r tau) at interior instants."""
    traj = thesis_ch4_trajectory()
    tight = SimulationOptions(t_final=t_final, mode="continuous", method="DOP853", rtol=1e-11, atol=1e-12,
                              record_dt=t_final / 100)
    res = simulate(arm, ctrl, traj, ConstantEffectiveness(DELTA), [0.5, 0.5], options=tight)
    phi = arm.parameters

    def split(t):
        y = res.dense(t)
        return y[:2], y[2:4], y[4:]

    def lyap(t):
        q, dq, x = split(t)
        qd, dqd, _ = traj.evaluate(t)
        e = qd - q
        return ctrl.lyapunov(x, arm.inertia(q), e, ctrl.filtered_error(e, dqd - dq), phi, DELTA)

    out = []
    for t in np.linspace(0.05 * t_final, 0.95 * t_final, count):
        q, dq, x = split(t)
        qd, dqd, ddqd = traj.evaluate(t)
        tau, _ = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        r = ctrl.filtered_error(qd - q, dqd - dq)
        out.append((
            (lyap(t + h) - lyap(t - h)) / (2 * h),
            lyapunov_rate_closed_form(arm, ctrl, q, dq, qd, dqd, ddqd),
            float(np.sum((DELTA - ctrl.delta_hat(x)) * r * tau)),
            float(np.sum(DELTA * r * tau)),
        ))
    return np.array(out), res


@pytest.fixture
def bac_gains():
    # gamma_delta = 0.3 keeps the estimate away from its bounds, where V1's log terms are ill-conditioned
    return dict(CH4_GAINS, gamma_delta=0.3, **CH4_BOUNDS)


def test_bac_v1_derivative_equals_closed_form(arm, bac_gains):
    rates, res = rates_along_run(arm, BAC(arm, **bac_gains))
    v_num, closed = rates[:, 0], rates[:, 1]
    assert np.all(res.delta_hat > -0.77 + 1e-3) and np.all(res.delta_hat < -0.5 - 1e-3)
    scale = np.max(np.abs(closed))
    np.testing.assert_allclose(v_num, closed, atol=1e-6 * scale)


def test_bac_printed_sign_misses_exactly_minus_two_dtilde_r_tau(arm, bac_gains):
    rates, _ = rates_along_run(arm, BAC(arm, update_sign="as_printed", **bac_gains))
    v_num, closed, dtilde_r_tau = rates[:, 0], rates[:, 1], rates[:, 2]
    scale = np.max(np.abs(closed))
    mismatch = v_num - closed
    assert np.max(np.abs(mismatch)) > 1e-2 * scale  # the identity (3.42) fails ...
    np.testing.assert_allclose(mismatch, -2.0 * dtilde_r_tau, atol=1e-6 * scale)  # ... by -2 dtilde r tau


def test_pac_v2_derivative_respects_inequality_3_47(arm):
    rates, res = rates_along_run(arm, PAC(arm, gamma_delta=25.0, epsilon=0.01, **CH4_BOUNDS, **CH4_GAINS), t_final=1.5)
    v_num, closed = rates[:, 0], rates[:, 1]
    scale = np.max(np.abs(closed))
    assert np.all(v_num <= closed + 1e-6 * scale)
    # and the inequality is not vacuous: the projection is active somewhere along this run
    assert np.max(closed - v_num) > 1e-3 * scale


def test_sac_derivative_misses_the_ignored_effectiveness_term(arm):
    rates, _ = rates_along_run(arm, SAC(arm, **CH4_GAINS))
    v_num, closed, delta_r_tau = rates[:, 0], rates[:, 1], rates[:, 3]
    scale = np.max(np.abs(closed))
    np.testing.assert_allclose(v_num, closed - delta_r_tau, atol=1e-6 * scale)
