"""QArm: first-principles model against Pinocchio, identities, reference figures, thesis discrepancies."""

import numpy as np
import pytest

from adaptarm.errors import ParameterError
from adaptarm.models import qarm, qarm_shoulder_elbow
from adaptarm.models.qarm import BETA
from adaptarm.models.qarm import RIGID_BODY_VALUES as RB

pin = pytest.importorskip("pinocchio")


def dh_se3(d, a, alpha):
    """Tz(d) Tx(a) Rx(alpha) as a Pinocchio SE3 (the fixed part of a DH transform)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    rot = np.array([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]])
    return pin.SE3(rot, np.array([a, 0.0, d]))


def pinocchio_qarm(m_load=0.0):
    """The same arm built independently in Pinocchio from the qarm.md figures (DH angles)."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0, 0, -RB["g"], 0, 0, 0]))
    fixed = [dh_se3(RB["lambda1"], 0, -np.pi / 2), dh_se3(0, RB["lambda2"], 0), dh_se3(0, 0, -np.pi / 2), dh_se3(RB["lambda3"], 0, 0)]
    coms = [[0, RB["lc1"], 0], [-RB["lc2"], 0, 0], [0, 0, RB["lc3"]], [0, 0, -RB["lc4"]]]
    inert = [np.diag([0, RB["I1A"], 0]), np.diag([RB["I2A"], RB["I2L"], RB["I2L"]]),
             np.diag([RB["I3L"], RB["I3L"], RB["I3A"]]), np.diag([RB["I4L"], RB["I4L"], RB["I4A"]])]
    masses = [RB["m1"], RB["m2"], RB["m3"], RB["m4"]]
    parent, placement = 0, pin.SE3.Identity()
    for i in range(4):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        f = fixed[i]
        # body i is rigidly attached to the DH frame i = (joint frame) * f
        model.appendBodyToJoint(jid, pin.Inertia(masses[i], np.array(coms[i], float), inert[i]), f)
        parent, placement = jid, f
    if m_load:
        model.appendBodyToJoint(parent, pin.Inertia(m_load, np.zeros(3), np.zeros((3, 3))), fixed[3])
    return model


def to_dh(phi):
    return np.asarray(phi) + np.array([0.0, BETA - np.pi / 2, -BETA, 0.0])


@pytest.mark.parametrize("m_load", [0.0, 0.35])
def test_four_joint_model_matches_pinocchio(rng, m_load):
    arm = qarm(friction=False, m_L=m_load)
    model = pinocchio_qarm(m_load)
    data = model.createData()
    for _ in range(50):
        phi = rng.uniform(-1.5, 1.5, 4)
        dphi = rng.uniform(-2, 2, 4)
        q = to_dh(phi)
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        np.testing.assert_allclose(arm.inertia(phi), m_pin, atol=1e-13)
        g_pin = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(arm.gravity(phi), g_pin, atol=1e-12)
        cdq_pin = pin.nonLinearEffects(model, data, q, dphi) - g_pin
        np.testing.assert_allclose(arm.coriolis(phi, dphi) @ dphi, cdq_pin, atol=1e-12)
        c_pin = pin.computeCoriolisMatrix(model, data, q, dphi)
        np.testing.assert_allclose(arm.coriolis(phi, dphi), c_pin, atol=1e-12)  # both Christoffel-consistent


def test_shoulder_elbow_model_is_the_block_of_the_full_model(rng):
    full = qarm(friction=False)
    two = qarm_shoulder_elbow(friction=False)
    for _ in range(50):
        phi = np.array([0.0, *rng.uniform(-1.4, 1.4, 2), 0.0])
        dphi = np.array([0.0, *rng.uniform(-2, 2, 2), 0.0])
        np.testing.assert_allclose(two.inertia(phi[1:3]), full.inertia(phi)[1:3, 1:3], atol=1e-14)
        np.testing.assert_allclose(two.gravity(phi[1:3]), full.gravity(phi)[1:3], atol=1e-13)
        np.testing.assert_allclose(two.coriolis(phi[1:3], dphi[1:3]) @ dphi[1:3], (full.coriolis(phi, dphi) @ dphi)[1:3], atol=1e-13)


@pytest.mark.parametrize("make", [lambda: qarm(m_L=0.2), lambda: qarm_shoulder_elbow(m_L=0.2, rotor_inertia=True)])
def test_identities(rng, make):
    arm = make()
    n = arm.n_joints
    h = 1e-6
    rigid = arm.rigid_body()
    for _ in range(60):
        q, dq, ddq = rng.uniform(-1.4, 1.4, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        m = arm.inertia(q)
        np.testing.assert_allclose(m, m.T, atol=1e-15)
        assert np.linalg.eigvalsh(m).min() > 0
        m_dot = (arm.inertia(q + h * dq) - arm.inertia(q - h * dq)) / (2 * h)
        s = m_dot - 2 * arm.coriolis(q, dq)
        np.testing.assert_allclose(s + s.T, 0.0, atol=1e-8)
        np.testing.assert_allclose(rigid.regressor(q, dq, ddq) @ rigid.parameters, rigid.inverse_dynamics(q, dq, ddq), atol=1e-13)
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, arm.inverse_dynamics(q, dq, ddq)), ddq, atol=1e-9)


def test_reference_figures_of_qarm_md():
    arm = qarm_shoulder_elbow(friction=False)
    # at home: M = [[0.14806, 0.03886], [0.03886, 0.03290]], G = [-1.583, -1.168] (truncated in qarm.md)
    np.testing.assert_allclose(arm.inertia([0, 0]), [[0.14806, 0.03886], [0.03886, 0.03290]], atol=6e-6)
    np.testing.assert_allclose(arm.gravity([0, 0]), [-1.583, -1.168], atol=1.1e-3)
    # classic two-link form M = [[p1 + 2 p3 c, p2 + p3 c], [p2 + p3 c, p2]], c = cos(theta3 + pi/2)
    for phi3 in (-0.9, 0.0, 0.6):
        m = arm.inertia([0.3, phi3])
        c = np.cos(phi3 - BETA + np.pi / 2)
        np.testing.assert_allclose(m, [[0.13615 + 2 * 0.04212 * c, 0.03290 + 0.04212 * c], [0.03290 + 0.04212 * c, 0.03290]], atol=3e-5)


def test_friction_and_rotor_inertia():
    arm = qarm_shoulder_elbow()
    np.testing.assert_allclose(arm.friction([0.5, -0.2]), [0.0457 * 0.5 + 0.6701, -0.001 * 0.2 - 0.6156])
    smooth = qarm_shoulder_elbow(friction_width=0.01)
    assert abs(smooth.friction([1e-4, 0.0])[0] - (0.0457e-4 + 0.6701 * np.tanh(0.01))) < 1e-15
    heavy = qarm_shoulder_elbow(rotor_inertia=True, friction=False)
    np.testing.assert_allclose(heavy.inertia([0, 0]) - qarm_shoulder_elbow(friction=False).inertia([0, 0]), np.diag([0.56, 0.14]),
                               atol=1e-15)


def test_printed_regressor_differs_from_derived(rng):
    derived = qarm_shoulder_elbow(friction=False)
    printed = qarm_shoulder_elbow(friction=False, regressor="as_printed")
    worst = 0.0
    for _ in range(20):
        q, dq, ddq = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 2)
        tau = derived.inverse_dynamics(q, dq, ddq)
        worst = max(worst, np.max(np.abs(printed.regressor(q, dq, ddq) @ printed.parameters - tau)))
        np.testing.assert_allclose(derived.regressor(q, dq, ddq) @ derived.parameters, tau, atol=1e-13)
    assert worst > 0.1  # N m: the printed regressor does not reproduce the dynamics


def test_bad_qarm_parameters():
    with pytest.raises(ParameterError, match="m_L"):
        qarm_shoulder_elbow(m_L=-0.1)
    with pytest.raises(ParameterError, match="unknown QArm parameter"):
        qarm(mass=1.0)
    with pytest.raises(ParameterError, match="regressor"):
        qarm_shoulder_elbow(regressor="printed")
