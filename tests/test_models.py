"""Two-link model: identities between independent computations (and against the sympy derivation)."""

import numpy as np
import pytest

from adaptarm.errors import ParameterError
from adaptarm.models import two_link_imi
from adaptarm.models.symbolic import two_link_imi as symbolic_two_link


def random_states(rng, count=200):
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(-10, 10, 2)


def test_inertia_symmetric_positive_definite(arm, rng):
    for q, _, _ in random_states(rng):
        m = arm.inertia(q)
        assert np.array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0.1  # lower bound: det / trace > 0.14 for these parameters


def test_skew_symmetry_of_mdot_minus_2c(arm, rng):
    h = 1e-6
    for q, dq, _ in random_states(rng):
        m_dot = (arm.inertia(q + h * dq) - arm.inertia(q - h * dq)) / (2 * h)  # independent of C
        s = m_dot - 2 * arm.coriolis(q, dq)
        np.testing.assert_allclose(s + s.T, 0.0, atol=1e-8)
        a = rng.normal(size=2)
        assert abs(a @ s @ a) < 1e-8 * (1 + a @ a)


def test_regressor_times_parameters_equals_dynamics(arm, rng):
    for q, dq, ddq in random_states(rng):
        tau = arm.inertia(q) @ ddq + arm.coriolis(q, dq) @ dq + arm.gravity(q) + arm.friction(dq)
        np.testing.assert_allclose(arm.regressor(q, dq, ddq) @ arm.parameters, tau, rtol=1e-13, atol=1e-12)


def test_forward_dynamics_inverts_inverse_dynamics(arm, rng):
    for q, dq, ddq in random_states(rng):
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, arm.inverse_dynamics(q, dq, ddq)), ddq, atol=1e-10)


def test_kernels_match_symbolic_derivation(arm, rng):
    dyn = symbolic_two_link()
    m_fn, c_fn, y_fn = dyn.lambdify("inertia"), dyn.lambdify("coriolis"), dyn.lambdify("regressor")
    phi = arm.parameters
    for q, dq, ddq in random_states(rng, 50):
        np.testing.assert_allclose(arm.inertia(q), m_fn(q, dq, ddq, phi), rtol=1e-14)
        np.testing.assert_allclose(arm.coriolis(q, dq), c_fn(q, dq, ddq, phi), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(arm.regressor(q, dq, ddq), y_fn(q, dq, ddq, phi), rtol=1e-14, atol=1e-15)


def test_christoffel_coriolis_matches_thesis_printed_vm(arm, rng):
    # Chapter 4 prints Vm = [[-p3 s2 dq2, -p3 s2 (dq1 + dq2)], [p3 s2 dq1, 0]]: it is Christoffel-consistent.
    p3 = arm.theta_dict()["p3"]
    for q, dq, _ in random_states(rng, 20):
        s2 = np.sin(q[1])
        printed = np.array([[-p3 * s2 * dq[1], -p3 * s2 * (dq[0] + dq[1])], [p3 * s2 * dq[0], 0.0]])
        np.testing.assert_allclose(arm.coriolis(q, dq), printed, rtol=1e-15, atol=1e-15)


def test_no_gravity_and_reference_inertia(arm):
    np.testing.assert_array_equal(arm.gravity([0.3, -1.0]), [0.0, 0.0])
    # M(0) = [[p1 + 2 p3, p2 + p3], [p2 + p3, p2]] with the thesis's numbers
    np.testing.assert_allclose(arm.inertia([0, 0]), [[3.957, 0.435], [0.435, 0.193]], rtol=1e-12)
    assert arm.parameter_dict() == {"p1": 3.473, "p2": 0.193, "p3": 0.242, "fd1": 5.3, "fd2": 1.1}


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"p1": -1.0}, "p1"), ({"p2": 0.0}, "p2"), ({"p3": 1.0}, "p3"), ({"fd1": -0.1}, "fd1"), ({"fd2": float("nan")}, "fd2")],
)
def test_bad_model_parameters_are_rejected(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        two_link_imi(**kwargs)


def test_bad_shapes_and_values(arm):
    with pytest.raises(ParameterError, match="q"):
        arm.inertia([0.0, 0.0, 0.0])
    with pytest.raises(ParameterError, match="dq"):
        arm.coriolis([0.0, 0.0], [np.nan, 0.0])
    with pytest.raises(ParameterError, match="unknown parameter"):
        arm.with_theta(p9=1.0)
    assert arm.with_theta(p2=0.196).theta_dict()["p2"] == 0.196
    assert arm.theta_dict()["p2"] == 0.193  # immutable: the original is unchanged


def test_model_is_immutable(arm):
    with pytest.raises(ValueError):
        arm.theta[0] = 1.0
    with pytest.raises(AttributeError):
        arm.name = "other"  # type: ignore[misc]
