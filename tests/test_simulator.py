"""Simulator: sampled-data semantics, convergence to continuous, divergence, results."""

import json

import numpy as np
import pytest

from adaptarm.actuators import ConstantEffectiveness, StepFault, TimeVaryingEffectiveness
from adaptarm.errors import ParameterError, SimulationDiverged
from adaptarm.laws import BAC, PAC, PD, SAC
from adaptarm.simulation import SimulationOptions, SimulationResult, simulate
from adaptarm.trajectories import thesis_ch4_trajectory

from .conftest import CH4_BOUNDS, CH4_GAINS

LAM = ConstantEffectiveness([-0.75, -0.75])


def run(arm, ctrl, lam=LAM, **opts):
    return simulate(arm, ctrl, thesis_ch4_trajectory(), lam, [0.5, 0.5], options=SimulationOptions(**opts))


def test_sampled_converges_to_continuous_first_order(arm):
    ctrl = PAC(arm, gamma_delta=25.0, **CH4_BOUNDS, **CH4_GAINS)
    cont = run(arm, ctrl, t_final=3.0, mode="continuous", rtol=1e-10, atol=1e-12, record_dt=0.01)
    errs = []
    for rate in (100.0, 200.0, 400.0, 800.0):
        samp = run(arm, ctrl, t_final=3.0, rate_hz=rate)
        step = int(round(rate / 100.0))
        errs.append(np.max(np.abs(samp.q[::step] - cont.q)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(np.diff(errs) < 0)
    assert np.all((ratios > 1.6) & (ratios < 2.6)), ratios  # zero-order hold: first order in 1/rate


def test_zero_order_hold_torque_is_constant_between_samples(arm):
    # with 10 RK4 sub-steps the recorded torque is the one held over each period: the plant result
    # must equal a hand-rolled loop that holds the same torques.
    ctrl = PD(arm, kp=20.0, kd=5.0)
    res = run(arm, ctrl, t_final=0.2, rate_hz=50.0, substeps=10)
    from adaptarm.simulation import rk4_step

    z = np.array([0.5, 0.5, 0.0, 0.0])
    h = 1 / 50 / 10
    for k in range(10):
        for j in range(10):
            z = rk4_step(lambda t, y, tau: np.concatenate((y[2:], arm.forward_dynamics(y[:2], y[2:], 0.25 * tau))),
                         k * 0.02 + j * h, z, h, res.tau[k])
    np.testing.assert_allclose(z[:2], res.q[-1], rtol=1e-13)


def test_divergence_names_time_and_signal(arm):
    ctrl = PD(arm, kp=1e3, kd=1.0)
    with pytest.raises(SimulationDiverged) as info:
        run(arm, ctrl, t_final=5.0, rate_hz=50.0, state_bound=1e3)
    assert info.value.signal in ("q1", "q2", "dq1", "dq2") and 0 < info.value.time <= 5.0
    assert "diverged at t =" in str(info.value)


def test_continuous_divergence_event(arm):
    ctrl = PD(arm, kp=20.0, kd=5.0)
    with pytest.raises(SimulationDiverged, match=r"q1|q2|dq"):
        run(arm, ctrl, t_final=2.0, mode="continuous", state_bound=0.6)


def test_step_fault_and_time_varying_effectiveness(arm):
    ctrl = PD(arm, kp=20.0, kd=5.0)
    fault = StepFault([0.0, 0.0], [-0.8, -0.8], t_fault=1.0)
    res = run(arm, ctrl, lam=fault, t_final=2.0)
    before, after = res.t < 1.0, res.t >= 1.0
    np.testing.assert_allclose(res.tau_applied[before], res.tau[before])
    np.testing.assert_allclose(res.tau_applied[after], 0.2 * res.tau[after], rtol=1e-15)
    cont = run(arm, ctrl, lam=fault, t_final=2.0, mode="continuous", rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(cont.q - res.q)) < 5e-3  # the solver restarts at the fault
    tv = TimeVaryingEffectiveness(lambda t: [-0.5 * np.sin(t) ** 2, 0.0], 2)
    assert tv.delta(np.pi / 2)[0] == pytest.approx(-0.5)
    with pytest.raises(ParameterError, match="delta"):
        TimeVaryingEffectiveness(lambda t: [-1.5, 0.0], 2)


def test_effectiveness_validation():
    with pytest.raises(ParameterError, match="delta"):
        ConstantEffectiveness([-1.0, 0.0])
    ConstantEffectiveness([-1.0, 0.0], allow_dead=True)  # a dead actuator, when asked for
    with pytest.raises(ParameterError, match="after"):
        StepFault([0.0], [-2.0], 1.0)
    with pytest.raises(ParameterError, match="t_fault"):
        StepFault([0.0], [-0.2], -1.0)


def test_options_validation():
    with pytest.raises(ValueError, match="rate_hz"):
        SimulationOptions(rate_hz=0.0)
    with pytest.raises(ValueError, match="mode"):
        SimulationOptions(mode="hybrid")
    with pytest.raises(ValueError, match="tfinal: Extra inputs are not permitted"):
        SimulationOptions(tfinal=3.0)


def test_mismatched_joint_counts(arm):
    with pytest.raises(ParameterError, match="effectiveness"):
        simulate(arm, PD(arm, kp=1.0, kd=1.0), thesis_ch4_trajectory(), ConstantEffectiveness([0.0]), [0.0, 0.0])
    with pytest.raises(ParameterError, match="q0"):
        simulate(arm, PD(arm, kp=1.0, kd=1.0), thesis_ch4_trajectory(), LAM, [0.0, np.nan])


def test_result_signals_save_load_and_table(arm, tmp_path):
    ctrl = BAC(arm, gamma_delta=25.0, **CH4_BOUNDS, **CH4_GAINS)
    res = run(arm, ctrl, t_final=1.0)
    np.testing.assert_allclose(res.e, res.qd - res.q)
    np.testing.assert_allclose(res.r, (res.dqd - res.dq) + 1.5 * res.e)
    df = res.to_pandas()
    assert {"t", "q1", "q2", "tau1", "tau_applied2", "phi_hat_p1", "delta_hat2", "V"} <= set(df.columns)
    assert len(df) == 1001
    res.save(tmp_path / "r")
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["controller"] == "bac" and len(summary["metrics"]["ise"]) == 2
    back = SimulationResult.load(tmp_path / "r")
    for name in ("t", "q", "tau", "phi_hat", "delta_hat", "lyapunov"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    for key, value in res.metrics.to_dict().items():
        np.testing.assert_allclose(back.metrics.to_dict()[key], value, rtol=1e-14)
    fig = res.plot("estimates")
    assert len(fig.axes) == 3  # phi_hat in kg m^2 (p1-p3), in N m s (fd1, fd2), and delta_hat
    with pytest.raises(ParameterError, match="kind"):
        res.plot("nonsense")


def test_sac_and_pd_results_have_consistent_shapes(arm):
    for ctrl in (SAC(arm, **CH4_GAINS), PD(arm, kp=10.0, kd=5.0)):
        res = run(arm, ctrl, t_final=0.1)
        assert res.delta_hat.shape == (101, 2) and np.all(res.delta_hat == 0)
        assert res.bound_enforcements == [0, 0]


def test_a_t_final_between_samples_ends_at_the_nearest_sample_and_says_so(arm):
    from adaptarm.simulation.options import DurationWarning

    with pytest.warns(DurationWarning, match=r"ends at the nearest sample, 1.33333 s \(give 1.33333 s or 1.66667 s"):
        opts = SimulationOptions(t_final=1.5, rate_hz=3.0, engine="python")
    res = simulate(arm, SAC(arm, **CH4_GAINS), thesis_ch4_trajectory(), LAM, [0.5, 0.5], options=opts)
    assert res.t[-1] == pytest.approx(4.0 / 3.0, rel=1e-12)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DurationWarning)
        SimulationOptions(t_final=0.3, rate_hz=1000.0)  # 300 samples, to round-off: no warning
