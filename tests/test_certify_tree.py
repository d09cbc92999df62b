"""Issue 20, the interval form of X for tree (URDF) arms (adaptarm.certify.tree, TreeForm).

Small regions and budgets: the whole file runs in well under a minute.
"""

import numpy as np
import pytest
from flint import arb

from adaptarm.analysis.lyapunov import auxiliary_term
from adaptarm.certify import CERTIFIED, SAMPLED, CertificationError, ratio_bound, region_from_mapping
from adaptarm.certify import tree as tr
from adaptarm.certify.balls import ARB, FLOAT, Dual, ball, variables
from adaptarm.certify.bound import (
    TreeForm,
    _branch_and_bound,
    _region_arrays,
    check_against_reference,
    interval_form,
    spectral_norm_upper,
)
from adaptarm.models.urdf import from_urdf, shipped_urdf
from adaptarm.scenarios.registry import get_scenario

FAST = dict(samples=300, starts=4, check_points=16)
# a small region of planar3 (three joints: 15 coordinates), off the trajectory's centre
SMALL = {
    "qd": [[0.40, 0.45], [0.20, 0.25], [0.10, 0.15]], "dqd": [[0.30, 0.35], [-0.2, -0.15], [0.1, 0.15]],
    "ddqd": [[-0.5, -0.45], [0.3, 0.35], [-0.2, -0.15]], "e": 0.01, "r": 0.03,
}


@pytest.fixture(scope="module")
def planar3():
    sc = get_scenario("planar3")
    setup = sc.build(sc.settings({}), "pac")
    return setup.model, np.asarray(setup.controller.mu, float)


@pytest.fixture(scope="module")
def small():
    return region_from_mapping(SMALL, 3)


def _reference(model, mu, v):
    n = model.n_joints
    qd, dqd, ddqd, e, r = (v[k * n:(k + 1) * n] for k in range(5))
    return auxiliary_term(model, qd - e, dqd - (r - mu * e), qd, dqd, ddqd, mu)


def _agreement(model, mu, form, count=20, seed=1, spread=1.5):
    """The largest |X_form - auxiliary_term| (floats and ball midpoints + radii) at seeded points."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(count):
        v = rng.uniform(-spread, spread, 5 * model.n_joints)
        want = _reference(model, mu, v)
        worst = max(worst, float(np.max(np.abs(np.array(form.x_float(v)) - want))))
        for b, w in zip(form.x_balls([arb(float(x)) for x in v]), want, strict=True):
            worst = max(worst, abs(float(b.mid()) - w) + float(b.rad()))
    return worst


# -- the tree form is X of the project's kernels ----------------------------------------------------

def test_tree_form_agrees_with_auxiliary_term_on_planar3(planar3, small):
    model, mu = planar3
    form = interval_form(model, mu)
    assert isinstance(form, TreeForm) and form.n == 3 and len(form.names) == 15
    assert _agreement(model, mu, form) <= 1e-9
    assert check_against_reference(form, small, np.random.default_rng(0), 20) <= 1e-9


@pytest.mark.parametrize("arm", ["arm7", "qarm"])
def test_tree_form_agrees_on_three_dimensional_arms(arm):
    """arm7 (a tilted axis, fixed rotations) and the QArm's URDF (viscous and tanh Coulomb friction):
    X and J agree with auxiliary_term (J against its central differences) though neither is certifiable."""
    model = get_scenario("arm7").model if arm == "arm7" else from_urdf(shipped_urdf("qarm"))
    mu = np.linspace(1.5, 2.5, model.n_joints)
    form = TreeForm(model, mu)
    assert _agreement(model, mu, form, count=10) <= 1e-9
    if arm == "qarm":
        assert np.any(tr.tree_arm(model).fc) and tr.tree_arm(model).width > 0  # the tanh path is exercised
    n = model.n_joints
    v = np.random.default_rng(2).uniform(-1.0, 1.0, 5 * n)
    j, h = form.jacobian_float(v), 1e-6
    for c in range(2 * n):
        up, down = v.copy(), v.copy()
        up[3 * n + c] += h
        down[3 * n + c] -= h
        fd = (_reference(model, mu, up) - _reference(model, mu, down)) / (2 * h)
        assert np.max(np.abs(j[:, c] - fd)) <= 1e-6 * max(1.0, float(np.max(np.abs(fd))))
    assert interval_form(model, mu) is None and "not exactly orthonormal" in tr.unsupported(model)


def test_coriolis_is_the_christoffel_form_for_a_and_b_apart(planar3):
    """rnea(q, v, w, a) = M a + C(q, v) w + G with the model's own M, C, G (C Christoffel, v != w)."""
    model, _ = planar3
    arm = tr.tree_arm(model).constants(FLOAT)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, v, w, a = rng.uniform(-2, 2, (4, 3))
        got = np.array(tr.rnea(arm, tr.rotations(FLOAT, arm, q), v, w, a), float) + np.array(arm.ia, float) * a
        want = model.inertia(q) @ a + model.coriolis(q, v) @ w + model.gravity(q)
        assert np.max(np.abs(got - want)) <= 1e-10


# -- the exact proof of X(w, 0) = 0 ------------------------------------------------------------------

def test_x_vanishes_at_zero_error_exactly(planar3):
    model, mu = planar3
    assert TreeForm(model, mu).vanishes_at_zero_error()
    # with viscous and (tanh) Coulomb friction in the plant and the regressor: tanh(dqd / w) as a symbol
    rough = model.with_theta(**{"joint1.fv": 0.3, "joint2.fc": 0.2, "joint3.fc": 0.05})
    assert tr.unsupported(rough) is None
    assert TreeForm(rough, mu).vanishes_at_zero_error()
    assert _agreement(rough, mu, TreeForm(rough, mu), count=5) <= 1e-9


def test_rotor_inertia_left_out_of_the_regressor_is_not_proved_to_vanish(planar3):
    """With the rotor inertias known (not estimated), Y phi lacks Ia ddq: X(w, 0) = Ia ddqd != 0."""
    model, mu = planar3
    known = model.with_theta(armature_estimated=0.0)
    form = TreeForm(known, mu)
    assert _agreement(known, mu, form, count=5) <= 1e-9  # still the project's X
    assert not form.vanishes_at_zero_error()


def test_unit_circle_reduction():
    from adaptarm.certify.balls import poly_ring

    ring = poly_ring(("s", "c", "x"))
    s, c, x = ring.gens()
    pairs = [(0, 1)]
    assert tr.reduce_unit_circle(x * (s**4 + 2 * s**2 * c**2 + c**4) - x, ring, pairs).is_zero()
    assert not tr.reduce_unit_circle(s**2 + c**2 - x, ring, pairs).is_zero()


# -- the ball enclosures ------------------------------------------------------------------------------

def test_nested_duals_give_second_derivatives():
    """d^2/dx dz of z x cos(x) in balls, levels apart: (cos x - x sin x)."""
    x0, z0 = 0.7, -1.3
    outer = variables([arb(x0), arb(z0)], arb(0), arb(1), level=1)
    inner = variables([arb(z0)], arb(0), arb(1), level=0)
    z = Dual(inner[0], outer[1].g, 1)
    f = z * outer[0] * ARB.cos(outer[0])
    d2 = f.g[0].g[0]  # d/dx of d/dz
    assert abs(float(d2.mid()) - (np.cos(x0) - x0 * np.sin(x0))) <= 1e-14
    assert abs(float(f.v.g[0].mid()) - x0 * np.cos(x0)) <= 1e-14  # d/dz


def test_mean_value_enclosure_contains_j_and_is_tighter(planar3, small):
    model, mu = planar3
    form = TreeForm(model, mu)
    lo, hi = _region_arrays(small)
    mv = form.jacobian_box(lo, hi)
    direct = form.jacobian_balls([ball(a, b) for a, b in zip(lo, hi, strict=True)])
    pts = np.random.default_rng(5).uniform(lo, hi, (300, lo.size)).T
    j = form.jacobian_float(pts)
    for i in range(3):
        for k in range(6):
            lower, upper = float(mv[i][k].lower()), float(mv[i][k].upper())
            assert np.all(j[i, k] >= lower - 1e-12) and np.all(j[i, k] <= upper + 1e-12)
    assert spectral_norm_upper(mv) <= spectral_norm_upper(direct)
    # a box 10x narrower: the mean value form's excess shrinks much faster than the box (second order)
    mid = 0.5 * (lo + hi)
    narrow = spectral_norm_upper(form.jacobian_box(mid - 0.05 * (hi - lo), mid + 0.05 * (hi - lo)))
    at_mid = float(np.linalg.norm(form.jacobian_float(mid), 2))
    assert spectral_norm_upper(mv) - at_mid > 10 * (narrow - at_mid) > 0


# -- the certified bound ------------------------------------------------------------------------------

def _brute_force(model, mu, region) -> float:
    """Differential evolution of ||X|| / ||z|| (auxiliary_term) over the region, z = t u, t in [1e-4, 1]."""
    from scipy.optimize import differential_evolution

    lo, hi = _region_arrays(region)
    n = model.n_joints

    def negative_ratio(x):
        v = x[:-1].copy()
        v[3 * n:] *= x[-1]
        return -float(np.linalg.norm(_reference(model, mu, v)) / max(np.linalg.norm(v[3 * n:]), 1e-300))

    bounds = list(zip(lo, hi, strict=True)) + [(1e-4, 1.0)]
    return -float(differential_evolution(negative_ratio, bounds, seed=7, maxiter=60, popsize=8, tol=1e-10).fun)


def test_certified_bound_on_planar3_is_above_brute_force_and_within_the_gap(planar3, small):
    model, mu = planar3
    res = ratio_bound(model, mu, small, rel_tol=0.05, max_boxes=400, max_dims=15, **FAST)
    brute = _brute_force(model, mu, small)
    assert res.status == CERTIFIED and res.converged, res.reason
    assert res.upper >= brute >= res.lower * (1 - 0.02)
    assert res.upper - brute <= (res.upper - res.lower) + 0.01 * res.upper
    assert res.gap < 0.06
    assert "exact" in res.method and "mean value" in res.method


def test_default_max_dims_certifies_three_joints_and_samples_seven(planar3, small):
    model, mu = planar3
    assert ratio_bound(model, mu, small, max_boxes=50, **FAST).status == CERTIFIED  # 15 coordinates: the default
    arm7 = get_scenario("arm7").model
    region = region_from_mapping({k: (v * 3)[:7] if isinstance(v, list) else v for k, v in SMALL.items()}, 7)
    res = ratio_bound(arm7, np.full(7, 2.0), region, samples=20, starts=0, check_points=4)  # sampled: keep it short
    assert res.status == SAMPLED and res.upper is None
    assert "not exactly orthonormal" in res.reason and "sampled, not certified" in res.reason


# -- mutations of X are caught ------------------------------------------------------------------------

def _wrong_sign(ops, k, mu, qd, dqd, ddqd, e, r, desired=True):
    """tree.auxiliary with a = ddqd - mu de (one sign): X(w, 0) = 0 still holds."""
    n = k.n
    de = [r[i] - mu[i] * e[i] for i in range(n)]
    q = [tr.sub(qd[i], e[i]) for i in range(n)]
    dq = [tr.sub(dqd[i], de[i]) for i in range(n)]
    a = [tr.sub(ddqd[i], tr.mul(mu[i], de[i])) for i in range(n)]
    b = [tr.add(dqd[i], tr.mul(mu[i], e[i])) for i in range(n)]
    tau = tr.rnea(k, tr.rotations(ops, k, q), dq, b, a)
    x = [tr.add(tau[i], tr.mul(k.ia[i], a[i])) for i in range(n)]
    return [tr.sub(x[i], y) for i, y in enumerate(tr.regressor_times(ops, k, qd, dqd, ddqd))] if desired else x


def _no_coriolis(ops, k, mu, qd, dqd, ddqd, e, r, desired=True):
    """tree.auxiliary with C(q, dq) b dropped (b = 0 in the polarised pass keeps M a + G only)."""
    n = k.n
    de = [tr.sub(r[i], tr.mul(mu[i], e[i])) for i in range(n)]
    q = [tr.sub(qd[i], e[i]) for i in range(n)]
    dq = [tr.sub(dqd[i], de[i]) for i in range(n)]
    a = [tr.add(ddqd[i], tr.mul(mu[i], de[i])) for i in range(n)]
    tau = tr.rnea(k, tr.rotations(ops, k, q), dq, [0] * n, a)
    x = [tr.add(tau[i], tr.mul(k.ia[i], a[i])) for i in range(n)]
    return [tr.sub(x[i], y) for i, y in enumerate(tr.regressor_times(ops, k, qd, dqd, ddqd))] if desired else x


@pytest.mark.parametrize(("broken", "vanishes"), [(_wrong_sign, True), (_no_coriolis, False)])
def test_mutations_are_caught_and_change_the_bound(planar3, small, broken, vanishes):
    model, mu = planar3
    # fast joints, so that the Coriolis terms weigh in J beside gravity
    lo, hi = _region_arrays(region_from_mapping({**SMALL, "dqd": [[2.0, 2.05], [-2.0, -1.95], [1.5, 1.55]]}, 3))
    good = _branch_and_bound(TreeForm(model, mu), lo, hi, 1e-6, 40).upper
    bad_form = TreeForm(model, mu, auxiliary=broken)
    assert bad_form.vanishes_at_zero_error() is vanishes
    assert _agreement(model, mu, bad_form, count=5) > 1e-4
    bad = _branch_and_bound(bad_form, lo, hi, 1e-6, 40).upper
    assert abs(bad - good) > 1e-3 * good  # gravity dominates ||J|| on planar3: the norm moves little ...
    mid = 0.5 * (lo + hi)  # ... its entries more
    assert np.max(np.abs(bad_form.jacobian_float(mid) - TreeForm(model, mu).jacobian_float(mid))) > 0.05
    with pytest.raises(CertificationError, match="disagrees with auxiliary_term"):
        ratio_bound(model, mu, small, max_boxes=20, max_dims=15, form=bad_form, **FAST)
