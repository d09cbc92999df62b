"""Control laws: reference values, the sign finding, gain condition, validation."""

import warnings

import numpy as np
import pytest

from adaptarm.errors import GainConditionWarning, ParameterError
from adaptarm.laws import BAC, PAC, PD, SAC, ComputedTorque, gain_condition_margin
from adaptarm.laws import kernels as K

from .conftest import CH4_BOUNDS, CH4_GAINS

REF = (np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([-0.5, 0.2]))  # qd, dqd, ddqd
Q, DQ = np.array([0.1, 0.1]), np.array([0.0, 0.2])


def test_sac_torque_reference_value(arm):
    ctrl = SAC(arm, **CH4_GAINS)
    x = ctrl.init()
    tau, dx = ctrl.evaluate(x, 0.0, Q, DQ, *REF)
    e, de = REF[0] - Q, REF[1] - DQ
    r = de + 1.5 * e
    yd = arm.regressor(*REF)
    expected = yd @ x + np.array([0.55, 0.6]) * r + 0.5 * 0.35**2 * r + e  # (3.17)
    np.testing.assert_allclose(tau, expected, rtol=1e-15)
    np.testing.assert_allclose(dx, 0.55 * yd.T @ r, rtol=1e-15)  # (3.18)


@pytest.mark.parametrize("cls", [BAC, PAC])
def test_estimating_controllers_divide_by_one_plus_delta_hat(arm, cls):
    sac = SAC(arm, **CH4_GAINS)
    ctrl = cls(arm, gamma_delta=25.0, delta_hat0=[-0.6, -0.7], **CH4_BOUNDS, **CH4_GAINS)
    x = ctrl.init()
    tau, _ = ctrl.evaluate(x, 0.0, Q, DQ, *REF)
    u, _ = sac.evaluate(x[:5], 0.0, Q, DQ, *REF)
    np.testing.assert_allclose(tau, u / (1 + np.array([-0.6, -0.7])), rtol=1e-15)  # (3.31)


def test_bac_sign_proof_consistent_versus_printed():
    dh, lo, hi, g = np.array([-0.6]), np.array([-0.77]), np.array([-0.5]), np.array([25.0])
    r, tau = np.array([0.3]), np.array([2.0])
    proof = K.bac_rate(dh, lo, hi, g, r, tau, K.SIGN_PROOF)
    printed = K.bac_rate(dh, lo, hi, g, r, tau, K.SIGN_AS_PRINTED)
    # (3.33) as printed: -gamma (dh - dmax)(dh - dmin) r tau
    np.testing.assert_allclose(printed, -25.0 * (dh - hi) * (dh - lo) * r * tau, rtol=1e-15)
    np.testing.assert_allclose(proof, -printed, rtol=1e-15)
    assert proof[0] < 0  # r tau > 0 (feedback opposing the error) lowers the estimate


def test_pac_sign_proof_consistent_versus_printed():
    lo, hi, g, eps = np.array([-0.77]), np.array([-0.5]), np.array([25.0]), 0.01
    r, tau = np.array([0.3]), np.array([2.0])
    interior = np.array([-0.6])
    # away from the boundary layer both laws are -gamma tau r
    for sign in (K.SIGN_PROOF, K.SIGN_AS_PRINTED):
        np.testing.assert_allclose(K.pac_rate(interior, lo, hi, eps, g, r, tau, sign), -25.0 * 0.6, rtol=1e-15)
    # at the lower bound, decreasing further: the proof law stops, the printed one keeps going
    at_lower = np.array([-0.77])
    assert K.pac_rate(at_lower, lo, hi, eps, g, r, tau, K.SIGN_PROOF)[0] == 0.0
    assert K.pac_rate(at_lower, lo, hi, eps, g, r, tau, K.SIGN_AS_PRINTED)[0] == pytest.approx(-15.0)


def test_gain_condition_margin_and_warning(arm):
    assert gain_condition_margin([0.55, 0.6], [1.5, 1.5], 0.5) == pytest.approx(0.05, abs=1e-15)
    bad = dict(CH4_GAINS, kn=0.2)  # 1/(4 kn) = 1.25 > min(kr, mu) = 0.55
    with pytest.warns(GainConditionWarning, match=r"3\.37"):
        ctrl = SAC(arm, **bad)
    assert ctrl.gain_margin == pytest.approx(0.55 - 1.25)
    with pytest.raises(ParameterError, match="gain condition"):
        SAC(arm, strict=True, **bad)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SAC(arm, strict=True, **CH4_GAINS)  # satisfied: no warning


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"kr": [0.5, -1.0]}, "kr"),
        ({"kr": [0.5, 0.5, 0.5]}, "kr"),
        ({"mu": 0.0}, "mu"),
        ({"kn": -1.0}, "kn"),
        ({"gamma_phi": [1.0, 1.0]}, "gamma_phi"),
        ({"gamma_phi": np.nan}, "gamma_phi"),
        ({"rho": -0.1}, "rho"),
        ({"zeta": [1.0, 2.0]}, "zeta"),
        ({"kr": [[1.0, 0.1], [0.0, 1.0]]}, "kr"),
        ({"gamma_delta": 0.0}, "gamma_delta"),
        ({"delta_min": -1.0}, "delta_min"),
        ({"delta_min": -0.4}, "delta_min"),
        ({"delta_hat0": -0.8}, "delta_hat0"),
        ({"delta_hat0": [-0.6, float("nan")]}, "delta_hat0"),
        ({"update_sign": "minus"}, "update_sign"),
        ({"phi_hat0": [1.0, 2.0]}, "phi_hat0"),
    ],
)
@pytest.mark.parametrize("cls", [BAC, PAC])
def test_bad_gains_rejected_with_the_parameter_named(arm, cls, overrides, name):
    kwargs = dict(CH4_GAINS, gamma_delta=25.0, **CH4_BOUNDS)
    kwargs.update(overrides)
    with pytest.raises(ParameterError, match=name):
        cls(arm, **kwargs)


def test_bac_rejects_initial_estimate_on_a_bound_pac_accepts_it(arm):
    with pytest.raises(ParameterError, match="delta_hat0"):
        BAC(arm, gamma_delta=25.0, delta_hat0=-0.5, **CH4_BOUNDS, **CH4_GAINS)
    PAC(arm, gamma_delta=25.0, delta_hat0=-0.5, **CH4_BOUNDS, **CH4_GAINS)


def test_pac_epsilon_range(arm):
    with pytest.raises(ParameterError, match="epsilon"):
        PAC(arm, gamma_delta=25.0, epsilon=0.2, **CH4_BOUNDS, **CH4_GAINS)
    with pytest.raises(ParameterError, match="epsilon"):
        PAC(arm, gamma_delta=25.0, epsilon=0.0, **CH4_BOUNDS, **CH4_GAINS)


@pytest.mark.parametrize("cls", [SAC, BAC, PAC])
def test_unknown_keyword_arguments_are_rejected(arm, cls):
    kwargs = dict(CH4_GAINS, gamma_delta=25.0, **CH4_BOUNDS) if cls is not SAC else dict(CH4_GAINS)
    with pytest.raises(TypeError, match="unexpected keyword"):
        cls(arm, learning_rate=1.0, **kwargs)


def test_baselines(arm):
    pd_ctrl = PD(arm, kp=[10.0, 5.0], kd=[2.0, 1.0])
    tau, dx = pd_ctrl.evaluate(pd_ctrl.init(), 0.0, Q, DQ, *REF)
    np.testing.assert_allclose(tau, [10.0, 5.0] * (REF[0] - Q) + [2.0, 1.0] * (REF[1] - DQ))
    assert dx.shape == (0,)
    ct = ComputedTorque(arm, kp=4.0, kd=3.0)
    tau, _ = ct.evaluate(ct.init(), 0.0, Q, DQ, *REF)
    v = REF[2] + 3.0 * (REF[1] - DQ) + 4.0 * (REF[0] - Q)
    np.testing.assert_allclose(tau, arm.inverse_dynamics(Q, DQ, v), rtol=1e-14)
    with pytest.raises(ParameterError, match="kd"):
        PD(arm, kp=1.0, kd=-1.0)


def test_rho_bounding_function(arm):
    ctrl = SAC(arm, kr=1.0, mu=1.0, kn=1.0, gamma_phi=1.0, zeta=[0.1, 0.5, 0.3, 0.2])
    e = np.array([3.0, 4.0])
    assert ctrl.rho(e) == pytest.approx(0.3 + 0.5 * 5.0)  # (3.16)
    assert SAC(arm, **CH4_GAINS).rho(e) == 0.35
