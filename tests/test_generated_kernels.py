"""Generated scalar plant kernels (``forward_dynamics_into``): equal to the array kernels they replace
in the loop and to the sympy derivation they come from, current with their generator, and used by
both engines with the same result as the array path."""

from dataclasses import replace

import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from adaptarm.models import TWO_LINK_KERNELS, two_link_imi  # noqa: E402
from adaptarm.models._two_link_generated import two_link_forward_dynamics_into  # noqa: E402
from adaptarm.models.base import spd_solve  # noqa: E402
from adaptarm.models.symbolic import TWO_LINK_GENERATED, generate_two_link  # noqa: E402
from adaptarm.models.symbolic import two_link_imi as two_link_symbolic  # noqa: E402
from adaptarm.scenarios import get_scenario  # noqa: E402
from adaptarm.simulation import simulate  # noqa: E402


def test_the_generated_file_is_what_the_derivation_generates():
    assert generate_two_link() == TWO_LINK_GENERATED.read_text()


def test_two_link_forward_dynamics_into_equals_the_array_kernels_and_the_derivation():
    rng = np.random.default_rng(7)
    dyn = two_link_symbolic()
    m_of = sp.lambdify((dyn.q, dyn.phi), dyn.inertia, "numpy")
    bias_of = sp.lambdify((dyn.q, dyn.dq, dyn.phi), dyn.coriolis * sp.Matrix(dyn.dq) + dyn.friction, "numpy")
    k = TWO_LINK_KERNELS
    out = np.empty(2)
    for _ in range(300):
        theta = two_link_imi().theta * rng.uniform(0.5, 1.5, 5)
        theta[2] = min(theta[2], 0.9 * np.sqrt(theta[0] * theta[1] - theta[1] ** 2))  # M positive definite
        q, dq, tau = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5, 2), rng.uniform(-50, 50, 2)
        two_link_forward_dynamics_into(theta, q, dq, tau, out)
        arrays = spd_solve(k.inertia(theta, q), tau - k.coriolis(theta, q, dq) @ dq - k.friction(theta, dq))
        symbolic = np.linalg.solve(np.asarray(m_of(q, theta), float), tau - np.asarray(bias_of(q, dq, theta), float).ravel())
        np.testing.assert_allclose(out, arrays, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out, symbolic, rtol=1e-10, atol=1e-10)


def test_a_matrix_that_is_not_positive_definite_gives_nan_as_spd_solve_does():
    theta = np.array([0.1, 0.193, 0.242, 5.3, 1.1])  # p1 p2 - p2^2 - p3^2 < 0
    out = np.zeros(2)
    two_link_forward_dynamics_into(theta, np.zeros(2), np.zeros(2), np.ones(2), out)
    assert np.isnan(out).all() and np.isnan(spd_solve(TWO_LINK_KERNELS.inertia(theta, np.zeros(2)), np.ones(2))).all()


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_the_loop_gives_the_same_run_with_the_generated_kernel_as_with_the_array_path(engine):
    sc = get_scenario("thesis-ch4")
    setup = sc.build(sc.settings({"t_final": 2.0}), "pac")
    arm = setup.model
    assert arm.kernels.forward_dynamics_into is two_link_forward_dynamics_into
    arrays = replace(arm, kernels=arm.kernels._replace(forward_dynamics_into=None))
    opts = setup.options.model_copy(update={"engine": engine})
    runs = [simulate(model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0, opts)
            for model in (arm, arrays)]
    for name in ("q", "dq", "tau", "delta_hat"):
        np.testing.assert_allclose(getattr(runs[0], name), getattr(runs[1], name), rtol=1e-9, atol=1e-12, err_msg=name)
    assert runs[0].metrics.ise == pytest.approx(runs[1].metrics.ise, rel=1e-9)


@pytest.mark.parametrize("joints", [2, 4])
def test_the_qarm_forward_dynamics_into_equals_the_array_kernels(joints):
    """The generated QArm plant (DH offsets, rotor inertias and Stribeck friction folded in) against the
    array kernels it replaces in the loop, solved, at random states and parameters: friction by sign
    and by tanh, with and without a Stribeck peak."""
    import importlib

    from adaptarm.models import qarm, qarm_shoulder_elbow

    Q = importlib.import_module("adaptarm.models.qarm")  # the module (adaptarm.models.qarm is also a function)

    arm = qarm_shoulder_elbow() if joints == 2 else qarm()
    k = arm.kernels
    names = Q.THETA_NAMES_2 if joints == 2 else Q.THETA_NAMES_4
    fd = Q.gen.qarm2_forward_dynamics_into if joints == 2 else Q.gen.qarm4_forward_dynamics_into
    assert k.forward_dynamics_into is fd
    rng = np.random.default_rng(11 + joints)
    out = np.empty(joints)
    for trial in range(200):
        theta = arm.theta.copy()
        for i, name in enumerate(names):
            if name.startswith(("bv", "bc", "bs", "jr", "m", "I")) and name != "m_L":
                theta[i] = rng.uniform(0.5, 1.5) * (theta[i] if theta[i] != 0 else 0.05)
        theta[names.index("m_L")] = rng.uniform(0.0, 0.3)
        theta[names.index("friction_width")] = (0.0, 1e-3, 0.05)[trial % 3]
        q, dq, tau = rng.uniform(-1.5, 1.5, joints), rng.uniform(-3, 3, joints), rng.uniform(-5, 5, joints)
        fd(theta, q, dq, tau, out)
        bias = k.coriolis(theta, q, dq) @ dq + k.gravity(theta, q) + k.friction(theta, dq)
        arrays = spd_solve(k.inertia(theta, q), tau - bias)
        np.testing.assert_allclose(out, arrays, rtol=1e-11, atol=1e-11, err_msg=f"trial {trial}")


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_a_qarm_run_with_the_generated_plant_equals_the_array_path(engine):
    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings({"t_final": 2.0, "fidelity": "motor"}), "pac")
    arm = setup.model
    arrays = replace(arm, kernels=arm.kernels._replace(forward_dynamics_into=None))
    opts = setup.options.model_copy(update={"engine": engine})
    runs = [simulate(model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0, opts,
                     sensor=setup.sensor, limits=setup.limits) for model in (arm, arrays)]
    assert runs[0].meta["engine"] == engine
    for name in ("q", "dq", "tau", "delta_hat"):
        np.testing.assert_allclose(getattr(runs[0], name), getattr(runs[1], name), rtol=1e-9, atol=1e-12, err_msg=name)
