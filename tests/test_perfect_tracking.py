"""Perfect-tracking torque: inverse dynamics of the desired trajectory of the true plant."""

import numpy as np
import pytest
from scipy.integrate import quad

from adaptarm.actuators.effectiveness import StepFault
from adaptarm.analysis.perfect_tracking import (
    perfect_tracking_cumulative,
    perfect_tracking_integrals,
    perfect_tracking_torque,
    time_to_reach,
)
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario


def _setup(name, **overrides):
    scenario = get_scenario(name)
    return scenario.build(scenario.settings(overrides), "pac")


def _quad_integrals(setup, t0, t1, effectiveness=None):
    """Independent reference: scipy quad of the squared inverse dynamics at the trajectory's points."""
    eff = effectiveness or getattr(setup.effectiveness, "effectiveness", setup.effectiveness)
    n = setup.model.n_joints

    def tau(t):
        qd, dqd, ddqd = setup.trajectory.evaluate(t)
        return setup.model.inverse_dynamics(qd, dqd, ddqd)

    applied = [quad(lambda t, j=j: tau(t)[j] ** 2, t0, t1, limit=2000, epsabs=0.0, epsrel=1e-12)[0] for j in range(n)]
    commanded = [quad(lambda t, j=j: (tau(t)[j] / (1.0 + eff.delta(t)[j])) ** 2, t0, t1, limit=2000,
                      epsabs=0.0, epsrel=1e-12)[0] for j in range(n)]
    return np.array(applied), np.array(commanded)


def test_torque_is_inverse_dynamics_pointwise():
    setup = _setup("thesis-ch4")
    t = np.array([0.0, 0.37, 1.9, 5.2, 13.0])
    pt = perfect_tracking_torque(setup.model, setup.trajectory, setup.effectiveness, t)
    for k, tk in enumerate(t):
        expected = setup.model.inverse_dynamics(*setup.trajectory.evaluate(tk))
        np.testing.assert_allclose(pt.applied[k], expected, rtol=1e-13, atol=1e-13)
    # delta = -0.75 on both joints: the command is four times the delivered torque (round-off only)
    np.testing.assert_allclose(pt.commanded, 4.0 * pt.applied, rtol=1e-13)
    with pytest.raises(ParameterError, match="t"):
        perfect_tracking_torque(setup.model, setup.trajectory, setup.effectiveness, np.zeros((2, 2)))


def test_two_link_integrals_match_quad():
    setup = _setup("thesis-ch4")
    pt = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 10.0)
    applied, commanded = _quad_integrals(setup, 0.0, 10.0)
    # Simpson on a 1 kHz grid of a smooth integrand: far below the printed digits
    np.testing.assert_allclose(pt.applied, applied, rtol=1e-9)
    np.testing.assert_allclose(pt.commanded, commanded, rtol=1e-9)


def test_chapter_4_reference_values():
    """The issue's figures: ~31.6 (applied, tau1) by 2 s and 144 by 10 s; 506 and 2,305 commanded."""
    setup = _setup("thesis-ch4")
    at2 = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 2.0)
    at10 = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 10.0)
    # to the printed digits: within half a unit of the last digit
    assert at2.applied[0] == pytest.approx(31.6, abs=0.05)
    assert at10.applied[0] == pytest.approx(144.0, abs=0.5)
    assert at2.commanded[0] == pytest.approx(506.0, abs=0.5)
    assert at10.commanded[0] == pytest.approx(2305.0, abs=0.5)


def test_qarm_case_matches_quad():
    setup = _setup("qarm-deficiency60")  # motor fidelity: friction (smooth Coulomb) and rotor inertia in the plant
    assert setup.model.theta_dict()["jr2"] > 0 and setup.model.theta_dict()["bc2"] > 0
    pt = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 10.0)
    applied, commanded = _quad_integrals(setup, 0.0, 10.0)
    # the tanh friction turns within ~0.05 s: still resolved by the 1 kHz grid to 1e-8
    np.testing.assert_allclose(pt.applied, applied, rtol=1e-8)
    np.testing.assert_allclose(pt.commanded, commanded, rtol=1e-8)
    # delta = -0.6: commanded = applied / 0.4^2 exactly
    np.testing.assert_allclose(pt.commanded, pt.applied / 0.16, rtol=1e-12)


def test_step_fault_is_integrated_piecewise():
    setup = _setup("thesis-ch4")
    fault = StepFault(before=[0.0, 0.0], after=[-0.75, -0.5], t_fault=1.3)
    pt = perfect_tracking_integrals(setup.model, setup.trajectory, fault, 4.0)
    a1, c1 = _quad_integrals(setup, 0.0, 1.3, fault)
    a2, c2 = _quad_integrals(setup, 1.3, 4.0, fault)
    np.testing.assert_allclose(pt.applied, a1 + a2, rtol=1e-9)
    np.testing.assert_allclose(pt.commanded, c1 + c2, rtol=1e-9)


def test_cumulative_agrees_and_time_to_reach():
    setup = _setup("thesis-ch4")
    t, applied, commanded = perfect_tracking_cumulative(setup.model, setup.trajectory, setup.effectiveness, 10.0)
    total = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 10.0)
    np.testing.assert_allclose(applied[-1], total.applied, rtol=1e-8)
    np.testing.assert_allclose(commanded[-1], total.commanded, rtol=1e-8)
    assert np.all(np.diff(applied, axis=0) >= -1e-12)  # a running integral of a square never decreases
    at2 = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 2.0)
    # the running integral reaches its 2 s value at 2 s (linear interpolation on a 1 ms grid)
    assert time_to_reach(t, commanded[:, 0], float(at2.commanded[0])) == pytest.approx(2.0, abs=1e-3)
    assert np.isnan(time_to_reach(t, commanded[:, 0], 2.0 * float(commanded[-1, 0])))
    assert time_to_reach(t, commanded[:, 0], -1.0) == 0.0


def test_bad_horizon_is_rejected():
    setup = _setup("thesis-ch4")
    with pytest.raises(ParameterError, match="t_final"):
        perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, 0.0)
