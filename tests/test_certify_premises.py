"""Issue 20, the other premises: (3.37), the effectiveness bounds, V's positive definiteness, the
discrete-time margin and the decrease condition, each against an independent computation."""

import itertools
import math

import numpy as np
import pytest
from flint import arb

from adaptarm.certify import premises as P
from adaptarm.certify import ratio_bound, region_from_mapping, region_from_scenario
from adaptarm.certify.balls import ball, symmetric_min_eigen_lower
from adaptarm.laws.controllers import BAC, PAC, SAC
from adaptarm.models import qarm_shoulder_elbow, two_link_imi

GAINS = dict(kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
BOUNDS = dict(delta_min=-0.77, delta_max=-0.5, gamma_delta=25.0)
SMALL = {"qd": [[0.2, 0.3], [0.9, 1.1]], "dqd": [[0.4, 0.5], [0.8, 1.0]], "ddqd": [[-0.6, -0.4], [-1.2, -0.9]],
         "e": 0.02, "r": 0.05}


def _region(delta=(-0.75, -0.75), **extra):
    data = dict(SMALL, delta=[list(delta)] * 2, **extra)
    return region_from_mapping(data, 2, estimator_bounds=([-0.77, -0.77], [-0.5, -0.5]))


@pytest.fixture(scope="module")
def model():
    return two_link_imi()


@pytest.fixture(scope="module")
def small_ratio(model):
    return ratio_bound(model, 1.5, region_from_mapping(SMALL, 2), samples=300, starts=4, check_points=16)


# -- (3.37) -------------------------------------------------------------------------------------------

def test_gain_condition_is_exact_and_a_bad_gain_fails():
    ok = P.gain_condition(np.array([0.55, 0.6]), np.array([1.5, 1.5]), 0.5)
    assert ok.status == P.CERTIFIED and ok.threshold == 0.5 and ok.margin == pytest.approx(0.05, abs=1e-15)
    bad = P.gain_condition(np.array([0.55, 0.6]), np.array([1.5, 1.5]), 0.4)  # 1/(4 kn) = 0.625 > 0.55
    assert bad.status == P.FAILS and bad.margin == pytest.approx(0.55 - 0.625, abs=1e-15)
    at_limit = P.gain_condition(np.array([0.5, 0.6]), np.array([1.5, 1.5]), 0.5)  # strict: equality fails
    assert at_limit.status == P.FAILS and at_limit.margin == 0.0
    assert P.gain_condition(np.array([1.0]), np.array([1.0]), 0.0).status == P.FAILS


# -- effectiveness ------------------------------------------------------------------------------------

def test_bac_needs_delta_strictly_inside_the_bounds(model):
    ctrl = BAC(model, **GAINS, **BOUNDS)
    inside = P.effectiveness_premise(ctrl, _region())
    assert inside.status == P.CERTIFIED and inside.margin == pytest.approx(0.02, abs=1e-12)
    on_bound = P.effectiveness_premise(ctrl, _region(delta=(-0.77, -0.75)))
    assert on_bound.status == P.FAILS and on_bound.margin == 0.0


def test_pac_needs_delta_inside_the_shrunk_box(model):
    ctrl = PAC(model, **GAINS, **BOUNDS, epsilon=0.01)
    assert P.effectiveness_premise(ctrl, _region()).margin == pytest.approx(0.01, abs=1e-12)
    assert P.effectiveness_premise(ctrl, _region(delta=(-0.76, -0.76))).status == P.CERTIFIED  # closed box: the edge holds
    out = P.effectiveness_premise(ctrl, _region(delta=(-0.765, -0.75)))
    assert out.status == P.FAILS and out.margin == pytest.approx(-0.005, abs=1e-12)
    wide = PAC(model, **GAINS, **BOUNDS, epsilon=0.03)  # the shrunk box [-0.74, -0.53] leaves -0.75 out
    assert P.effectiveness_premise(wide, _region()).status == P.FAILS


def test_sac_proof_assumes_no_deficiency(model):
    ctrl = SAC(model, **GAINS)
    plain = region_from_mapping(dict(SMALL, delta=[[0.0, 0.0]] * 2), 2)
    assert P.effectiveness_premise(ctrl, plain).status == P.CERTIFIED
    deficient = region_from_mapping(dict(SMALL, delta=[[-0.75, -0.75]] * 2), 2)
    assert P.effectiveness_premise(ctrl, deficient).status == P.FAILS


# -- lmin(M) and V's positive definiteness --------------------------------------------------------------

def test_min_eigen_lower_bounds_every_member_of_a_ball_matrix(rng):
    for _ in range(200):
        c = rng.normal(size=(3, 3))
        c = c @ c.T + rng.uniform(-0.5, 2.0) * np.eye(3)
        rad = rng.uniform(0.0, 0.05, (3, 3))
        rad = np.maximum(rad, rad.T)
        balls = [[arb(float(c[i, j]), float(rad[i, j])) for j in range(3)] for i in range(3)]
        bound = symmetric_min_eigen_lower(balls)
        for _ in range(20):
            d = rng.uniform(-1.0, 1.0, (3, 3)) * rad
            d = np.triu(d) + np.triu(d, 1).T  # a symmetric member
            assert np.linalg.eigvalsh(c + d)[0] >= bound - 1e-12
        assert bound >= np.linalg.eigvalsh(c)[0] - np.linalg.norm(rad) - 1e-9  # and not looser than Weyl's


@pytest.mark.parametrize("where", ["thesis-ch4", "one-sided"])
def test_inertia_bound_is_below_a_dense_grid_and_close_to_it(model, where):
    # thesis-ch4: q2 in about [-1.37, 1.37], the minimum inside; one-sided: q2 in [0.2, 1.0], the minimum at an end
    region = region_from_scenario("thesis-ch4", "pac", samples=2001) if where == "thesis-ch4" else _region()
    if where == "one-sided":
        region = region.with_overrides({"qd": [[0.0, 0.1], [0.25, 0.95]], "e": 0.05})
    res = P.inertia_bound(model, region)
    a, b = P.q_box(region)[1]
    grid = min(float(np.linalg.eigvalsh(model.inertia(np.array([0.0, q2])))[0]) for q2 in np.linspace(a, b, 20001))
    assert res.lower is not None and res.lower <= grid
    assert res.lower >= grid * (1 - 2e-3)  # converged to rel_tol 1e-3 of the sampled minimum (with slack)
    assert res.sampled >= grid - 1e-12  # a value at points: never below the grid's minimum by more than rounding
    prem = P.lyapunov_premise(PAC(model, **GAINS, **BOUNDS), res)
    assert prem.status == P.CERTIFIED and prem.value == res.lower


def test_inertia_bound_encloses_cos_over_a_piece():
    # the ball of cos over a piece contains cos at its points, so M's balls contain M there
    for lo, hi in ((-1.37, -1.0), (-0.1, 0.1), (2.9, 3.3)):
        c = ball(lo, hi).cos()
        for x in np.linspace(lo, hi, 101):
            assert float(c.lower()) <= math.cos(x) <= float(c.upper())


def test_arms_without_an_interval_form_get_a_sampled_lyapunov_premise():
    arm = qarm_shoulder_elbow()
    region = region_from_mapping({"qd": [[-0.5, 0.5]] * 2, "dqd": [[0, 0]] * 2, "ddqd": [[0, 0]] * 2, "e": 0.05, "r": 0.1}, 2)
    res = P.inertia_bound(arm, region, samples=200)
    assert res.lower is None and "not certified" in res.method
    assert P.lyapunov_premise(SAC(arm, **GAINS), res).status == P.SAMPLED


# -- the discrete-time margin -------------------------------------------------------------------------

def test_discrete_margin_against_a_float_computation(model):
    ctrl = PAC(model, **GAINS, **BOUNDS)
    region = _region(delta_hat=[[-0.77, -0.5]] * 2)
    res = P.inertia_bound(model, region)
    prem = P.discrete_margin_premise(ctrl, region, res, mode="sampled", rate_hz=1000.0)
    d = (1 - 0.75) / (1 - 0.77)
    want = 1e-3 * d * (0.6 + 0.5 * 0.35**2) / res.lower
    assert prem.status == P.CERTIFIED and prem.value == pytest.approx(want, rel=1e-12) and prem.value >= want
    slow = P.discrete_margin_premise(PAC(model, **{**GAINS, "rho": 20.0}, **BOUNDS), region, res, mode="sampled", rate_hz=100.0)
    assert slow.status == P.FAILS and slow.value > 2.0  # kn rho^2 = 200 at 100 Hz on lmin(M) ~ 0.15
    assert P.discrete_margin_premise(ctrl, region, res, mode="continuous", rate_hz=0.0).status == P.NOT_APPLICABLE


# -- (3.29) and the decrease condition ------------------------------------------------------------------

def test_ratio_premise_statuses_follow_the_bounds(small_ratio):
    lo, up = small_ratio.lower, small_ratio.upper
    assert P.ratio_premise(small_ratio, up * 1.001, 0.0).status == P.CERTIFIED
    fails = P.ratio_premise(small_ratio, lo * 0.9, 0.0)
    assert fails.status == P.FAILS and fails.value == lo
    assert P.ratio_premise(small_ratio, 0.5 * (lo + up), 0.0).status == P.UNDECIDED


def test_decrease_condition_equals_the_thesis_premises_for_the_rescaled_gains(small_ratio):
    s = small_ratio.upper
    kr, mu = np.array([0.55, 0.6]), np.array([1.5, 1.5])
    for kn, rho in ((0.5, 0.35), (0.5, s * 1.2), (0.01, s * 3.0), (0.02, 2.0)):
        dec = P.decrease_condition(kr, mu, kn, rho, small_ratio)
        rescaled = P.gain_condition(kr, mu, kn * rho * rho / (s * s))  # rho' = S: (3.29) holds with equality
        assert (dec.status == P.CERTIFIED) == (rescaled.status == P.CERTIFIED)
        thesis = P.ratio_premise(small_ratio, rho, 0.0).holds and P.gain_condition(kr, mu, kn).holds
        assert not thesis or dec.holds  # (3.29) and (3.37) imply it
    assert not P.decrease_condition(kr, mu, 0.5, 0.35, small_ratio).required


# -- positive definiteness of M on tree (URDF) arms -----------------------------------------------------

@pytest.fixture(scope="module")
def planar3_arm():
    from adaptarm.scenarios.registry import get_scenario

    sc = get_scenario("planar3")
    return sc.build(sc.settings({}), "pac")


def _grid_lmin(model, box, points):
    axes = [np.linspace(a, b, points) if b > a else np.array([a]) for a, b in box]
    return min(float(np.linalg.eigvalsh(model.inertia(np.array(q)))[0]) for q in itertools.product(*axes))


def test_tree_inertia_bound_is_below_a_dense_grid_and_close_to_it(planar3_arm):
    setup, planar3_arm = planar3_arm, planar3_arm.model
    # M of a serial arm does not depend on q1: the grid spans q2 and q3 (the model's own kernel, not the balls)
    region = region_from_mapping({"qd": [[0.0, 0.0], [0.3, 1.1], [-0.9, -0.2]], "dqd": [[0, 0]] * 3,
                                  "ddqd": [[0, 0]] * 3, "e": 0.05, "r": 0.1}, 3)
    res = P.inertia_bound(planar3_arm, region, samples=300)
    box = P.q_box(region)
    grid = _grid_lmin(planar3_arm, [(box[0][0], box[0][0]), box[1], box[2]], 121)
    assert res.lower is not None and 0.0 < res.lower <= grid
    # three joints converge slowly (lmin is small beside M's entries): within 25 % in the default 4000 pieces
    assert res.lower >= 0.75 * grid
    assert "Newton-Euler" in res.method
    assert P.lyapunov_premise(setup.controller, res).status == P.CERTIFIED


def test_tree_inertia_balls_contain_the_kernel_inertia(planar3_arm):
    # the ball matrix over a box contains model.inertia (the compiled kernels' formula) at points of it
    from adaptarm.certify import tree

    planar3_arm = planar3_arm.model
    arm = tree.tree_arm(planar3_arm).constants(P.ARB)
    rng = np.random.default_rng(3)
    lo, hi = np.array([-0.2, 0.4, -0.8]), np.array([0.1, 0.7, -0.5])
    balls = P._tree_inertia_balls(arm, lo, hi)
    for q in rng.uniform(lo, hi, (50, 3)):
        m = planar3_arm.inertia(q)
        for i in range(3):
            for j in range(3):
                assert balls[i][j].lower() <= m[i, j] <= balls[i][j].upper()


def test_seven_joint_trees_get_a_sampled_lyapunov_premise():
    from adaptarm.scenarios.registry import get_scenario

    sc = get_scenario("arm7")
    model = sc.build(sc.settings({}), "pac").model
    region = region_from_scenario(sc, "pac", settings=sc.settings({}))
    res = P.inertia_bound(model, region, samples=100)
    assert res.lower is None and "7 joints" in res.method and "not certified" in res.method
