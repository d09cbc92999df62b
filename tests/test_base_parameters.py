"""Base parameters: the reduced regressor reproduces the full one's torques, has full column rank,
and on the thesis's two-link arm its row space holds exactly the p1, p2, p3 of chapter 4."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import lstsq

from adaptarm.errors import ParameterError
from adaptarm.models.identifiable import base_parameters

pytest.importorskip("pinocchio")
from adaptarm.models.urdf import from_urdf, shipped_urdf  # noqa: E402


def _states(n, count, seed):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)) for _ in range(count)]


@pytest.mark.parametrize("name", ["two_link", "planar3", "arm7"])
def test_the_base_regressor_reproduces_the_torques_and_has_full_rank(name):
    arm = from_urdf(shipped_urdf(name), friction={"joint1": (0.4, 0.3)})
    base = base_parameters(arm, samples=max(200, arm.n_parameters))
    beta = base.beta(arm.parameters)
    rows = []
    for q, dq, ddq in _states(arm.n_joints, 60, seed=99):  # states the basis was not found on
        y = arm.regressor(q, dq, ddq)
        full = y @ arm.parameters
        np.testing.assert_allclose(base.reduce(y) @ beta, full, rtol=1e-9, atol=1e-9 * max(1.0, np.max(np.abs(full))))
        rows.append(base.reduce(y))
    singular = np.linalg.svd(np.vstack(rows) / np.linalg.norm(np.vstack(rows), axis=0), compute_uv=False)
    assert singular[-1] > 1e-6 * singular[0]  # full column rank on an exciting set of states
    assert base.n_base < arm.n_parameters


def _functional(names, terms):
    c = np.zeros(len(names))
    for name, coef in terms.items():
        c[names.index(name)] = coef
    return c


def test_on_the_two_link_arm_the_base_parameters_are_the_thesis_p1_p2_p3():
    from adaptarm.models import two_link_imi

    arm = from_urdf(shipped_urdf("two_link"))
    base = base_parameters(arm)
    names, l1 = arm.parameter_names, 0.359
    assert base.n_base == 8  # four inertial groups (p1, p2, p3 and m2 y2), fv and fc per joint
    thesis = two_link_imi().parameter_dict()
    beta = base.beta(arm.parameters)
    for label, terms in (("p1", {"link1.Izz": 1.0, "link2.Izz": 1.0, "link2.m": l1 ** 2}),
                         ("p2", {"link2.Izz": 1.0}), ("p3", {"link2.mx": l1})):
        c = _functional(names, terms)
        a, *_ = lstsq(base.regrouping.T, c)  # c = a K: the combination is identifiable
        assert np.max(np.abs(base.regrouping.T @ a - c)) < 1e-9, label
        assert a @ beta == pytest.approx(thesis[label], rel=1e-12), label
    for never in ("link1.Ixx", "link1.m", "link1.mx"):  # these never reach the joints of a horizontal arm
        c = _functional(names, {never: 1.0})
        a, *_ = lstsq(base.regrouping.T, c)
        assert np.max(np.abs(base.regrouping.T @ a - c)) > 0.1, never
    assert any("link2.m" in line for line in base.describe())


def test_too_few_samples_is_a_clean_error():
    with pytest.raises(ParameterError, match="samples"):
        base_parameters(from_urdf(shipped_urdf("arm7")), samples=5)


def test_the_base_model_reproduces_the_torques_with_the_fewest_parameters_and_runs_compiled():
    """``base_model``: its regressor times its parameters (beta) is the full model's at fresh states;
    M, C, G, F are the full model's; the laws then estimate beta, compiled and in Python alike, and
    their Lyapunov function compares the estimates with the plant's beta."""
    from adaptarm.errors import ParameterError
    from adaptarm.models import two_link_imi
    from adaptarm.models.identifiable import base_model, parameters_in
    from adaptarm.scenarios import get_scenario

    arm = from_urdf(shipped_urdf("arm7"), rotor_inertia={"joint2": 0.3, "joint5": 0.1})
    reduced = base_model(arm)
    assert reduced.n_parameters == base_parameters(arm).n_base < arm.n_parameters
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, dq, ddq = rng.uniform(-2.5, 2.5, (3, 7))
        full = arm.regressor(q, dq, ddq) @ arm.parameters
        np.testing.assert_allclose(reduced.regressor(q, dq, ddq) @ reduced.parameters, full, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(reduced.inertia(q), arm.inertia(q), rtol=0, atol=0)
    np.testing.assert_allclose(parameters_in(reduced, arm), reduced.parameters, rtol=1e-12)
    np.testing.assert_array_equal(parameters_in(arm, arm), arm.parameters)
    with pytest.raises(ParameterError, match="no map"):
        parameters_in(reduced, from_urdf(shipped_urdf("arm7")))
    with pytest.raises(ParameterError, match="URDF"):
        base_model(two_link_imi())
    sc = get_scenario("planar3")
    runs = {engine: sc.run(sc.settings({"t_final": 0.5, "base_parameters": True, "engine": engine}), "pac")
            for engine in ("python", "compiled")}
    assert runs["compiled"].meta["engine"] == "compiled"
    assert runs["compiled"].phi_hat.shape[1] == sc.base_model.n_parameters == base_parameters(sc.model).n_base
    np.testing.assert_allclose(runs["compiled"].q, runs["python"].q, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(runs["compiled"].lyapunov, runs["python"].lyapunov, rtol=1e-9, atol=1e-12)
    # the estimates are labelled, and compared, in the base model's parameters
    res = runs["compiled"]
    assert tuple(res.parameter_names) == sc.base_model.parameter_names
    assert list(res.meta["true_parameters"]) == list(sc.base_model.parameter_names)
    np.testing.assert_allclose(list(res.meta["true_parameters"].values()), res.phi_hat[0], rtol=1e-12)
    assert any(c.startswith("phi_hat_") and c.endswith("_r") for c in res.to_pandas().columns)
    for key, value in (("gamma_phi", [0.1] * sc.model.n_parameters), ("gamma_phi_pac", [0.1] * sc.model.n_parameters),
                       ("phi_hat0", [0.0] * sc.model.n_parameters)):
        with pytest.raises(ParameterError, match=key):
            sc.run(sc.settings({"t_final": 0.1, "base_parameters": True, key: value}), "pac")
