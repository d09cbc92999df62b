"""Issue 20, first step: the region and a certified bound of sup ||X|| / ||z|| (adaptarm.certify).

Small regions and small budgets: each bound here takes about a second.
"""

import itertools

import numpy as np
import pytest
from flint import arb

from adaptarm.analysis.lyapunov import auxiliary_term
from adaptarm.certify import (
    CERTIFIED,
    SAMPLED,
    CertificationError,
    Region,
    ratio_bound,
    region_from_mapping,
    region_from_scenario,
)
from adaptarm.certify import two_link as tl
from adaptarm.certify.balls import ARB, ball, spectral_norm_upper
from adaptarm.certify.bound import TwoLinkForm, _branch_and_bound, _region_arrays, check_against_reference
from adaptarm.errors import ParameterError
from adaptarm.models import two_link_imi

MU = np.array([1.5, 1.5])
FAST = dict(samples=300, starts=4, check_points=16)

# A small region off the thesis trajectory's centre: every coordinate has a small range.
SMALL = {
    "qd": [[0.2, 0.3], [0.9, 1.1]], "dqd": [[0.4, 0.5], [0.8, 1.0]], "ddqd": [[-0.6, -0.4], [-1.2, -0.9]],
    "e": 0.02, "r": 0.05,
}


@pytest.fixture(scope="module")
def model():
    return two_link_imi()


@pytest.fixture(scope="module")
def small():
    return region_from_mapping(SMALL, 2)


def _state(v: np.ndarray) -> tuple[np.ndarray, ...]:
    return tuple(v[2 * k : 2 * k + 2] for k in range(5))


def _reference(model, v: np.ndarray) -> np.ndarray:
    qd, dqd, ddqd, e, r = _state(v)
    return auxiliary_term(model, qd - e, dqd - (r - MU * e), qd, dqd, ddqd, MU)


def _random_points(region: Region, count: int, seed: int) -> np.ndarray:
    lo, hi = _region_arrays(region)
    return np.random.default_rng(seed).uniform(lo, hi, (count, lo.size))


# -- the interval form agrees with the independent auxiliary_term ---------------------------------------

def test_interval_x_agrees_with_auxiliary_term_at_points(model, small):
    """The ball evaluation of X at point balls equals auxiliary_term to 1e-9 and encloses it."""
    form = TwoLinkForm(model, MU)
    for v in _random_points(region_from_scenario("thesis-ch4", "pac"), 50, seed=1):
        want = _reference(model, v)
        got = form.x_balls([arb(float(x)) for x in v])
        for b, w in zip(got, want, strict=True):
            assert abs(float(b.mid()) - w) <= 1e-9
            assert float(b.rad()) <= 1e-12
    assert check_against_reference(form, small, np.random.default_rng(0), 20) <= 1e-9


def test_jacobian_matches_central_differences_of_auxiliary_term(model, small):
    form = TwoLinkForm(model, MU)
    h = 1e-6
    for v in _random_points(small, 10, seed=2):
        j = form.jacobian_float(v)
        for k in range(4):  # z = [e1, e2, r1, r2] at positions 6..9 of the flat vector
            dv = np.zeros(10)
            dv[6 + k] = h
            fd = (_reference(model, v + dv) - _reference(model, v - dv)) / (2 * h)
            np.testing.assert_allclose(j[:, k], fd, atol=1e-7)


def test_ball_jacobian_encloses_float_jacobian_over_the_box(model, small):
    form = TwoLinkForm(model, MU)
    lo, hi = _region_arrays(small)
    balls = form.jacobian_balls([ball(a, b) for a, b in zip(lo, hi, strict=True)])
    for v in _random_points(small, 200, seed=3):
        j = form.jacobian_float(v)
        for i, k in itertools.product(range(2), range(4)):
            assert balls[i][k].contains(arb(float(j[i, k])))


def test_x_vanishes_at_zero_error_exactly(model):
    assert TwoLinkForm(model, MU).vanishes_at_zero_error()


def test_spectral_norm_upper_bounds_every_member(rng):
    for _ in range(30):
        mid = rng.normal(size=(2, 4))
        rad = rng.uniform(0, 0.1, size=(2, 4))
        balls = [[arb(float(m), float(r)) for m, r in zip(mr, rr, strict=True)] for mr, rr in zip(mid, rad, strict=True)]
        bound = spectral_norm_upper(balls)
        for _ in range(20):
            member = mid + rad * rng.uniform(-1, 1, size=mid.shape)
            assert np.linalg.norm(member, 2) <= bound
        # the bound it states (arb rounds a radius up to 30 bits: 1e-8 relative)
        assert bound <= (np.linalg.norm(mid, 2) + np.linalg.norm(rad)) * (1 + 1e-8)


# -- the bound against brute force ----------------------------------------------------------------------

def _brute_force(model, region: Region) -> float:
    """A global maximisation of ||X|| / ||z|| with auxiliary_term, independent of ratio_bound's sampler:
    scipy's differential evolution over the desired-state box, the error box and a scale t of z
    (z = t u, t in [1e-4, 1], so that small errors in every direction count), polished by L-BFGS-B."""
    from scipy.optimize import differential_evolution

    lo, hi = _region_arrays(region)

    def negative_ratio(x: np.ndarray) -> float:
        v = x[:10].copy()
        v[6:] *= x[10]
        return -float(np.linalg.norm(_reference(model, v)) / max(np.linalg.norm(v[6:]), 1e-300))

    bounds = list(zip(lo, hi, strict=True)) + [(1e-4, 1.0)]
    res = differential_evolution(negative_ratio, bounds, seed=7, maxiter=150, popsize=12, tol=1e-10, polish=True)
    return -float(res.fun)


def test_certified_bound_is_above_brute_force_and_within_the_gap(model, small):
    res = ratio_bound(model, MU, small, rel_tol=0.05, max_boxes=3000, **FAST)
    brute = _brute_force(model, small)
    assert res.status == CERTIFIED and res.certified
    assert res.converged
    assert res.upper >= brute
    assert res.lower <= res.upper
    # the brute force lands inside the reported interval [lower, upper] (1 % slack: either search may fall short)
    assert res.upper - brute <= (res.upper - res.lower) + 0.01 * res.upper
    assert abs(brute - res.lower) <= 0.02 * res.upper
    assert res.gap == pytest.approx((res.upper - res.lower) / res.lower)
    assert res.gap < 0.1


def test_more_boxes_never_loosen_the_bound(model, small):
    lo, hi = _region_arrays(small)
    form = TwoLinkForm(model, MU)
    few = _branch_and_bound(form, lo, hi, 1e-6, 20)
    more = _branch_and_bound(form, lo, hi, 1e-6, 400)
    assert more.upper <= few.upper
    assert not few.converged and few.boxes <= 20


# -- mutations of X are caught ------------------------------------------------------------------------

def _wrong_sign_auxiliary(ops, th, phi, mu, qd, dqd, ddqd, e, r):
    """tl.auxiliary with one sign flipped: ddqd - mu de instead of ddqd + mu de (X(w, 0) = 0 still holds)."""
    de = [r[i] - mu[i] * e[i] for i in range(2)]
    dq = [dqd[i] - de[i] for i in range(2)]
    q2 = qd[1] - e[1]
    c, s = ops.cos(q2), ops.sin(q2)
    m, cm, f = tl.inertia(th, c), tl.coriolis(th, s, dq), tl.friction(th, dq)
    a = [ddqd[i] - mu[i] * de[i] for i in range(2)]
    b = [dqd[i] + mu[i] * e[i] for i in range(2)]
    yd_phi = tl.regressor_times(phi, ops.cos(qd[1]), ops.sin(qd[1]), dqd, ddqd)
    return [m[i][0] * a[0] + m[i][1] * a[1] + cm[i][0] * b[0] + cm[i][1] * b[1] + f[i] - yd_phi[i] for i in range(2)]


def _no_coriolis(th, s, dq):
    return (0 * s, 0 * s), (0 * s, 0)


def _mismatch(model, form, region) -> float:
    worst = 0.0
    for v in _random_points(region, 20, seed=5):
        got = [float(b.mid()) for b in form.x_balls([arb(float(x)) for x in v])]
        worst = max(worst, float(np.max(np.abs(np.array(got) - _reference(model, v)))))
    return worst


def test_wrong_sign_is_caught_and_changes_the_bound(model, small):
    lo, hi = _region_arrays(small)
    good = _branch_and_bound(TwoLinkForm(model, MU), lo, hi, 1e-6, 200).upper
    bad_form = TwoLinkForm(model, MU, auxiliary=_wrong_sign_auxiliary)
    assert bad_form.vanishes_at_zero_error()  # this mutation keeps X(w, 0) = 0: only the point comparison sees it
    assert _mismatch(model, bad_form, small) > 1e-4
    bad = _branch_and_bound(bad_form, lo, hi, 1e-6, 200).upper
    assert abs(bad - good) > 0.01 * good
    with pytest.raises(CertificationError, match="disagrees with auxiliary_term"):
        ratio_bound(model, MU, small, max_boxes=50, form=bad_form, **FAST)


def test_dropped_coriolis_is_caught_and_changes_the_bound(model, small, monkeypatch):
    lo, hi = _region_arrays(small)
    good = _branch_and_bound(TwoLinkForm(model, MU), lo, hi, 1e-6, 200).upper
    monkeypatch.setattr(tl, "coriolis", _no_coriolis)
    form = TwoLinkForm(model, MU)
    assert _mismatch(model, form, small) > 1e-4
    assert not form.vanishes_at_zero_error()  # X(w, 0) = -C(qd, dqd) dqd != 0: the ratio is unbounded
    bad = _branch_and_bound(form, lo, hi, 1e-6, 200).upper
    assert abs(bad - good) > 0.01 * good
    with pytest.raises(CertificationError):
        ratio_bound(model, MU, small, max_boxes=50, **FAST)


# -- the region ---------------------------------------------------------------------------------------

def test_region_from_scenario_covers_the_trajectory_and_states_its_source():
    region = region_from_scenario("thesis-ch4", "bac", horizon=10.0, samples=2001)
    t = np.linspace(0.0, 10.0, 7919)  # another grid than the region's
    from adaptarm.scenarios.registry import get_scenario

    sc = get_scenario("thesis-ch4")
    refs = sc.build(sc.settings({}), "bac").trajectory.evaluate_many(t)
    for key, values in zip(("qd", "dqd", "ddqd"), refs, strict=True):
        box = np.array(getattr(region, key))
        assert np.all(values >= box[:, 0]) and np.all(values <= box[:, 1]), key
    assert region.e == ((-0.05, 0.05), (-0.05, 0.05)) and region.r == ((-0.2, 0.2), (-0.2, 0.2))
    assert region.delta_hat == ((-0.77, -0.5), (-0.77, -0.5))
    assert region.delta == ((-0.75, -0.75), (-0.75, -0.75))
    assert "thesis-ch4 / bac" in region.to_dict()["source"]


def test_region_overrides_from_a_table():
    region = region_from_scenario("thesis-ch4", "pac", overrides={"e": [0.01, 0.03], "delta_hat": [[-0.7, -0.6], [-0.7, -0.6]]})
    assert region.e == ((-0.01, 0.01), (-0.03, 0.03))
    assert region.delta_hat == ((-0.7, -0.6), (-0.7, -0.6))
    assert "overridden: delta_hat, e" in region.source


@pytest.mark.parametrize(("overrides", "key", "words"), [
    ({"e": [[0.05, -0.05], [-0.05, 0.05]]}, "region.e[0]", "inverted"),
    ({"qd": [[0.5, 0.4], [0.0, 1.0]]}, "region.qd[0]", "low <= high"),
    ({"dqd": [[float("nan"), 1.0], [0.0, 1.0]]}, "region.dqd[0]", "finite"),
    ({"r": [[0.0, 0.0], [-0.1, 0.1]]}, "region.r[0]", "contain 0 and have a positive width"),
    ({"e": [[0.01, 0.05], [-0.05, 0.05]]}, "region.e[0]", "contain 0"),
    ({"e": 0.0}, "region.e", "> 0"),
    ({"delta_hat": [[-0.8, -0.5], [-0.7, -0.6]]}, "region.delta_hat[0]", "[-0.77, -0.5]"),
    ({"delta": [[-0.7, -0.6], [-0.7, -0.45]]}, "region.delta[1]", "outside the estimator's bounds"),
    ({"qd": [[0.0, 1.0]]}, "region.qd", "expected 2 entries"),
    ({"ddq": 1.0}, "region.ddq", "unknown key; valid keys: qd, dqd, ddqd, e, r"),
])
def test_bad_regions_name_the_key_and_the_allowed_range(overrides, key, words):
    with pytest.raises(ParameterError) as info:
        region_from_scenario("thesis-ch4", "pac", overrides=overrides, samples=101)
    assert info.value.parameter == key
    assert words in info.value.message


def test_empty_and_estimate_less_regions_are_refused():
    with pytest.raises(ParameterError, match="empty region") as info:
        Region(qd=(), dqd=(), ddqd=(), e=(), r=())
    assert info.value.parameter == "region.qd"
    with pytest.raises(ParameterError, match="estimates no effectiveness") as info:
        region_from_scenario("thesis-ch4", "sac", overrides={"delta_hat": [[-0.7, -0.6], [-0.7, -0.6]]}, samples=101)
    assert info.value.parameter == "region.delta_hat"
    with pytest.raises(ParameterError) as info:
        region_from_mapping({k: v for k, v in SMALL.items() if k != "r"}, 2)
    assert info.value.parameter == "region.r"


# -- what is not certified says so -----------------------------------------------------------------

def test_too_many_dimensions_gives_a_sampled_bound_labelled_so(model, small):
    res = ratio_bound(model, MU, small, max_dims=5, **FAST)
    assert res.status == SAMPLED and not res.certified
    assert res.upper is None and res.gap is None
    assert "intractable" in res.reason and "sampled, not certified" in res.reason
    assert res.lower > 0.0
    assert res.to_dict()["status"] == "sampled, not certified"


def test_bad_arguments_are_refused(model, small):
    for kwargs, name in (({"rel_tol": 0.0}, "rel_tol"), ({"max_boxes": 0}, "max_boxes"), ({"samples": True}, "samples")):
        with pytest.raises(ParameterError) as info:
            ratio_bound(model, MU, small, **kwargs)
        assert info.value.parameter == name


def test_interval_arithmetic_is_sound_for_the_trig_terms():
    """cos and sin of a ball (with derivatives) contain the values at sampled points."""
    x = ball(0.3, 1.4)
    for t in np.linspace(0.3, 1.4, 50):
        assert ARB.cos(x).contains(arb(float(np.cos(t))))
        assert ARB.sin(x).contains(arb(float(np.sin(t))))
