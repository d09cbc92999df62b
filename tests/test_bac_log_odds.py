"""BAC's effectiveness update integrated exactly in log-odds coordinates (issue: BAC stuck on a bound)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from adaptarm.actuators import ConstantEffectiveness
from adaptarm.laws import BAC
from adaptarm.laws import kernels as K
from adaptarm.scenarios import get_scenario
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.trajectories import thesis_ch4_trajectory

from .conftest import CH4_BOUNDS, CH4_GAINS

LO, HI = np.array([-0.77, 0.2]), np.array([-0.5, 0.6])


@settings(max_examples=200, deadline=None)
@given(u=st.lists(st.floats(1e-9, 1 - 1e-9), min_size=2, max_size=2))
def test_log_odds_round_trip(u):
    x = LO + np.array(u) * (HI - LO)
    back = K.bounded_from_log_odds(K.log_odds_of_bounded(x, LO, HI), LO, HI)
    np.testing.assert_allclose(back, x, rtol=0, atol=4 * np.spacing(np.abs(x).max()))


@settings(max_examples=200, deadline=None)
@given(l=st.lists(st.floats(-30, 30), min_size=2, max_size=2), r_tau=st.lists(st.floats(-50, 50), min_size=2, max_size=2),
       sign=st.sampled_from([K.SIGN_PROOF, K.SIGN_AS_PRINTED]))
def test_log_odds_rate_is_3_33_by_the_chain_rule(l, r_tau, sign):
    # d(delta_hat)/dt = d(delta_hat)/dl * dl/dt must equal (3.33) written in delta_hat itself
    l = np.array(l)
    gamma = np.array([25.0, 3.0])
    r, tau = np.array(r_tau), np.ones(2)
    dh = K.bounded_from_log_odds(l, LO, HI)
    sig = 1.0 / (1.0 + np.exp(-l))
    via_log_odds = (HI - LO) * sig * (1 - sig) * K.bac_log_odds_rate(LO, HI, gamma, r, tau, sign)
    direct = K.bac_rate(dh, LO, HI, gamma, r, tau, sign)
    np.testing.assert_allclose(via_log_odds, direct, rtol=1e-9, atol=1e-12 * np.max(np.abs(r)) * 25)


def test_bounded_from_log_odds_keeps_relative_precision_next_to_a_bound():
    l = np.array([-30.0, 30.0])
    dh = K.bounded_from_log_odds(l, np.array([0.2, 0.2]), np.array([0.6, 0.6]))
    # distances to the nearer bound: W e^-30 / (1 + e^-30) ~ 3.7e-14, resolved to better than 1e-2 relative
    want = 0.4 * np.exp(-30.0) / (1 + np.exp(-30.0))
    assert (dh[0] - 0.2) == pytest.approx(want, rel=1e-2)
    assert (0.6 - dh[1]) == pytest.approx(want, rel=1e-2)


def _held_log_odds_solution(res, ctrl):
    """Tight continuous solution of dl/dt = -s gamma W r tau with r tau held over each sample."""
    h = res.t[1] - res.t[0]
    width = ctrl.upper - ctrl.lower
    r_tau = res.r * res.tau

    def rhs(t, l):
        k = min(int(t / h * (1 + 1e-12)), len(res.t) - 2)
        return -ctrl.sign * ctrl.gamma_delta * width * r_tau[k]

    # integrate sample by sample so every held value is applied over exactly its own interval
    l = res.states["delta_log_odds"][0].copy()
    out = [l.copy()]
    for k in range(len(res.t) - 1):
        sol = solve_ivp(lambda t, y, k=k: -ctrl.sign * ctrl.gamma_delta * width * r_tau[k],
                        (res.t[k], res.t[k + 1]), l, method="DOP853", rtol=1e-12, atol=1e-12)
        l = sol.y[:, -1]
        out.append(l.copy())
    return np.array(out)


@pytest.mark.parametrize("rate_hz", [20.0, 100.0, 1000.0])
@pytest.mark.parametrize("gamma", [25.0, 2500.0])
@pytest.mark.parametrize("update_sign", ["proof", "as_printed"])
def test_bac_never_sticks_and_follows_the_continuous_log_odds_solution(arm, rate_hz, gamma, update_sign):
    ctrl = BAC(arm, gamma_delta=gamma, update_sign=update_sign, **CH4_BOUNDS, **CH4_GAINS)
    t_final = 1.0 if rate_hz == 1000.0 else 3.0
    res = simulate(arm, ctrl, thesis_ch4_trajectory(), ConstantEffectiveness([-0.75, -0.75]), [0.5, 0.5],
                   options=SimulationOptions(t_final=t_final, rate_hz=rate_hz, state_bound=1e9, engine="python"))
    l = res.states["delta_log_odds"]
    # the state is the log-odds: finite means strictly inside the bounds, whatever the float delta_hat shows
    assert np.all(np.isfinite(l))
    lo, hi = ctrl.lower, ctrl.upper
    assert np.all(res.delta_hat >= lo) and np.all(res.delta_hat <= hi)
    # the float estimate equals a bound only where its true distance W e^-|l| is below that bound's ULP
    on_bound = (res.delta_hat == lo) | (res.delta_hat == hi)
    distance = (hi - lo) * np.exp(-np.abs(l))
    assert np.all(distance[on_bound] < np.spacing(np.maximum(np.abs(lo), np.abs(hi)))[np.nonzero(on_bound)[1]])
    assert sum(res.bound_enforcements) == 0
    # never stuck: wherever r tau is not zero the log-odds move, at the rate (3.33) gives them
    moves = np.diff(l, axis=0)
    assert np.all((moves != 0) | (res.r[:-1] * res.tau[:-1] == 0))
    # and the whole log-odds trajectory is the tight continuous solution with r tau held
    if rate_hz < 1000.0:  # (the 1 kHz case has the same code path; 1000 solve_ivp calls would only cost time)
        ref = _held_log_odds_solution(res, ctrl)
        scale = np.maximum(1.0, np.abs(ref))
        np.testing.assert_allclose(l / scale, ref / scale, rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_default_bac_leaves_the_neighbourhood_of_its_bound(mode):
    # The old sampled update froze delta_hat_1 at -0.7699999999999994 from t = 3 s to 40 s; with the
    # log-odds state it comes back.  Reference (independent re-implementation, log-odds solved
    # exactly): -0.7659 at 20 s, -0.7639 at 40 s, int e^2 = 0.4465, 0.1303.  At 40 s the estimate
    # moves fast, so the 1 kHz sampled run sits 1.1e-3 above the continuous one there.
    sc = get_scenario("thesis-ch4")
    extra = {"engine": "python"} if mode == "sampled" else {"mode": "continuous", "record_dt": 0.01}
    res = sc.run(sc.settings(extra), "bac")
    at = {t: res.delta_hat[np.searchsorted(res.t, t), 0] for t in (3.0, 20.0, 40.0)}
    assert at[20.0] == pytest.approx(-0.7659, abs=5e-4)
    assert at[40.0] == pytest.approx(-0.7639, abs=5e-4 if mode == "continuous" else 1.5e-3)
    late = res.delta_hat[res.t >= 3.0, 0]
    assert np.unique(late).size > 1000  # not a frozen value
    m = res.metrics
    assert m.ise[0] == pytest.approx(0.4465, rel=3e-3) and m.ise[1] == pytest.approx(0.1303, rel=1e-3)


def test_sampled_log_odds_converge_to_the_closed_loop_continuous_log_odds(arm):
    # Independent of the sampled code path: the continuous mode integrates the whole closed loop with
    # solve_ivp.  The sampled log-odds must approach it at first order in the sample period.
    ctrl = BAC(arm, gamma_delta=25.0, **CH4_BOUNDS, **CH4_GAINS)
    args = (arm, ctrl, thesis_ch4_trajectory(), ConstantEffectiveness([-0.75, -0.75]), [0.5, 0.5])
    t_final = 2.0  # |l| reaches about 36 here: the estimate comes within 1e-16 of its bound
    grid = 1.0 / 500.0
    cont = simulate(*args, options=SimulationOptions(t_final=t_final, mode="continuous", rtol=1e-11, atol=1e-12,
                                                     record_dt=grid, method="DOP853"))
    errors = []
    for rate in (500.0, 4000.0):
        res = simulate(*args, options=SimulationOptions(t_final=t_final, rate_hz=rate, engine="python"))
        step = int(round(rate * grid))
        errors.append(float(np.max(np.abs(res.states["delta_log_odds"][::step] - cont.states["delta_log_odds"]))))
    assert np.max(np.abs(cont.states["delta_log_odds"])) > 5.0  # the estimate did come close to a bound
    assert errors[1] < 0.25 * errors[0]  # 8x the rate: at least 4x closer (first order gives 8x)
    assert errors[1] < 0.05
