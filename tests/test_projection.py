"""Projection operator (3.35) and the bounded sampled-data updates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adaptarm.actuators import ConstantEffectiveness
from adaptarm.laws import BAC, PAC
from adaptarm.laws import kernels as K
from adaptarm.laws.kernels import projection
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.trajectories import thesis_ch4_trajectory

from .conftest import CH4_BOUNDS, CH4_GAINS

LO, HI = np.array([-0.77, -0.9, 0.0]), np.array([-0.5, 0.4, 2.0])


@settings(max_examples=300, deadline=None)
@given(
    u=st.lists(st.floats(0, 1), min_size=3, max_size=3),
    v=st.lists(st.floats(0, 1), min_size=3, max_size=3),
    y=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
    eps_frac=st.floats(0.01, 0.49),
)
def test_projection_property_3_35(u, v, y, eps_frac):
    eps = eps_frac * float(np.min(HI - LO))
    theta = LO + np.array(u) * (HI - LO)  # in Omega
    star = LO + eps + np.array(v) * (HI - LO - 2 * eps)  # in Omega_eps
    yv = np.array(y)
    assert (theta - star) @ (projection(theta, yv, LO, HI, eps) - yv) <= 1e-9 * (1 + np.abs(yv).sum())


def test_projection_cases():
    eps = 0.1
    y = np.array([1.0, -1.0, 1.0])
    np.testing.assert_array_equal(projection(np.array([-0.6, 0.0, 1.0]), y, LO, HI, eps), y)  # interior
    out = projection(np.array([-0.55, -0.85, 2.0]), y, LO, HI, eps)
    np.testing.assert_allclose(out, [0.5, -0.5, 0.0])  # scaled inside the layer, zero on the bound
    out = projection(np.array([-0.55, -0.85, 2.0]), -y, LO, HI, eps)
    np.testing.assert_allclose(out, -y)  # pointing inwards: untouched


def test_clipped_step_counts_and_keeps_bounds():
    x = np.array([1.0, -0.76])
    out, hits = K.clipped_euler_step(x, np.array([0.0, -100.0]), 1e-3, 1, np.array([-0.77]), np.array([-0.5]))
    assert out[1] == -0.77 and hits[0] == 1.0 and out[0] == 1.0


@pytest.mark.parametrize("rate_hz", [20.0, 100.0, 1000.0])
@pytest.mark.parametrize("cls", [BAC, PAC])
@pytest.mark.parametrize("update_sign", ["proof", "as_printed"])
def test_sampled_estimates_never_leave_bounds_for_any_step(arm, cls, rate_hz, update_sign):
    # gamma = 2500 makes every Euler step jump through the boundary layer
    ctrl = cls(arm, gamma_delta=2500.0, update_sign=update_sign, **CH4_BOUNDS, **CH4_GAINS)
    res = simulate(arm, ctrl, thesis_ch4_trajectory(), ConstantEffectiveness([-0.75, -0.75]), [0.5, 0.5],
                   options=SimulationOptions(t_final=3.0, rate_hz=rate_hz, state_bound=1e9))
    lo, hi = np.array(CH4_BOUNDS["delta_min"]), np.array(CH4_BOUNDS["delta_max"])
    assert np.all(res.delta_hat >= lo) and np.all(res.delta_hat <= hi)
    if cls is BAC:  # the exact log-odds update needs no enforcement; its state stays finite (interior)
        assert sum(res.bound_enforcements) == 0 and np.all(np.isfinite(res.states["delta_log_odds"]))
    else:
        assert sum(res.bound_enforcements) > 0  # the large gain really did need the clipped update
    assert res.bound_hits.shape == res.delta_hat.shape
