"""Models from URDF: adaptarm's tree kernels against Pinocchio on every shipped file, the properties
the proofs need, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm.errors import ParameterError
from adaptarm.models.urdf import from_urdf, shipped_urdf

pin = pytest.importorskip("pinocchio")
SHIPPED = ("two_link", "planar3", "arm7")
RTOL = 1e-10


def _pin(name, **lock):
    model = pin.buildModelFromUrdf(str(shipped_urdf(name)))
    if lock:
        q_ref = pin.neutral(model)
        for jname, angle in lock.items():
            q_ref[model.idx_qs[model.getJointId(jname)]] = angle
        model = pin.buildReducedModel(model, [model.getJointId(j) for j in lock], q_ref)
    return model, model.createData()


def _states(n, count=8, seed=3):
    rng = np.random.default_rng(seed)
    return [tuple(rng.uniform(-2.0, 2.0, n) for _ in range(3)) for _ in range(count)]


def _close(ours, theirs, what):
    scale = max(1.0, float(np.max(np.abs(theirs))))
    assert np.max(np.abs(np.asarray(ours) - theirs)) <= RTOL * scale, what


@pytest.mark.parametrize("name", SHIPPED)
def test_dynamics_equal_pinocchio_at_random_states(name):
    arm = from_urdf(shipped_urdf(name))
    model, data = _pin(name)
    assert arm.n_joints == model.nv
    for q, dq, ddq in _states(arm.n_joints):
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
        _close(arm.inertia(q), m_pin, "M")
        _close(arm.gravity(q), pin.computeGeneralizedGravity(model, data, q), "G")
        c_pin = pin.computeCoriolisMatrix(model, data, q, dq)
        _close(arm.coriolis(q, dq), c_pin, "C")
        _close(arm.coriolis(q, dq) @ dq, pin.nonLinearEffects(model, data, q, dq) - data.g, "C dq")
        # Pinocchio's rnea has no friction (the file's <dynamics> is ours to apply)
        _close(arm.inverse_dynamics(q, dq, ddq) - arm.friction(dq), pin.rnea(model, data, q, dq, ddq), "inverse dynamics")
        y_pin = pin.computeJointTorqueRegressor(model, data, q, dq, ddq)
        _close(arm.regressor(q, dq, ddq)[:, :10 * arm.n_joints], y_pin, "regressor")


@pytest.mark.parametrize("name", SHIPPED)
def test_regressor_times_parameters_is_the_inverse_dynamics_with_friction(name):
    n = from_urdf(shipped_urdf(name)).n_joints
    arm = from_urdf(shipped_urdf(name), friction={f"joint{i + 1}": (0.1 * (i + 1), 0.05 * (i + 1)) for i in range(n)})
    for q, dq, ddq in _states(n):
        direct = arm.inertia(q) @ ddq + arm.coriolis(q, dq) @ dq + arm.gravity(q) + arm.friction(dq)
        _close(arm.regressor(q, dq, ddq) @ arm.parameters, direct, "Y phi")
        _close(arm.inverse_dynamics(q, dq, ddq), direct, "ID")


@pytest.mark.parametrize("name", SHIPPED)
def test_mdot_minus_2c_is_skew_symmetric(name):
    arm = from_urdf(shipped_urdf(name))
    h = 1e-6
    for q, dq, _ in _states(arm.n_joints, count=4):
        m_dot = (arm.inertia(q + h * dq) - arm.inertia(q - h * dq)) / (2 * h)
        s = m_dot - 2 * arm.coriolis(q, dq)
        assert np.max(np.abs(s + s.T)) <= 1e-7 * max(1.0, np.max(np.abs(m_dot)))


def test_the_kernels_compile_and_agree_with_python():
    numba = pytest.importorskip("numba")
    from adaptarm._kernel import enable_numba
    from adaptarm.models import tree as T

    enable_numba()  # the kernels are registered with numba on demand (alone, this test would not have it)

    @numba.njit
    def all_terms(theta, q, dq, ddq):
        return (T.tree_inertia(theta, q), T.tree_coriolis(theta, q, dq), T.tree_gravity(theta, q),
                T.tree_regressor(theta, q, dq, ddq), T.tree_rnea(theta, q, dq, ddq, True))

    arm = from_urdf(shipped_urdf("arm7"))
    q, dq, ddq = _states(7, count=1)[0]
    compiled = all_terms(arm.theta, q, dq, ddq)
    python = (arm.inertia(q), arm.coriolis(q, dq), arm.gravity(q), arm.regressor(q, dq, ddq),
              T.tree_rnea(arm.theta, q, dq, ddq, True))
    for a, b in zip(compiled, python, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_locked_joints_equal_pinocchio_reduced_model():
    arm = from_urdf(shipped_urdf("arm7"), fixed={"joint1": 0.3, "joint7": -0.2})
    model, data = _pin("arm7", joint1=0.3, joint7=-0.2)
    assert arm.n_joints == 5 == model.nv and arm.parameter_names[0] == "link2.m"
    for q, dq, ddq in _states(5):
        _close(arm.inverse_dynamics(q, dq, ddq), pin.rnea(model, data, q, dq, ddq), "locked ID")
    chosen = from_urdf(shipped_urdf("arm7"), joints=["joint2", "joint4"], fixed={"joint3": 0.5})
    assert chosen.n_joints == 2


def test_a_continuous_joint_is_locked_at_the_angle_asked_for(tmp_path):
    # issue 20: a URDF "continuous" joint (Pinocchio: cos, sin) was locked at 0 whatever fixed said
    text = shipped_urdf("arm7").read_text()
    assert 'name="joint2" type="revolute"' in text
    spun = tmp_path / "arm7-continuous.urdf"
    spun.write_text(text.replace('name="joint2" type="revolute"', 'name="joint2" type="continuous"'))
    full = pin.buildModelFromUrdf(str(spun))
    jid = full.getJointId("joint2")
    assert full.nqs[jid] == 2  # the case under test: a two-number configuration
    angle = 0.9
    arm = from_urdf(spun, fixed={"joint2": angle})
    twin = from_urdf(shipped_urdf("arm7"), fixed={"joint2": angle})  # the same arm with a revolute joint2
    at_zero = from_urdf(spun, fixed={"joint2": 0.0})
    data = full.createData()
    kept = [full.idx_vs[full.getJointId(f"joint{i}")] for i in (1, 3, 4, 5, 6, 7)]
    worst_gap = 0.0
    for q, dq, ddq in _states(6):
        _close(arm.inverse_dynamics(q, dq, ddq), twin.inverse_dynamics(q, dq, ddq), "continuous vs revolute twin")
        # independently: Pinocchio's full arm with joint2 held at the angle, at rest and not accelerating
        q_full = pin.neutral(full)
        v_full, a_full = np.zeros(full.nv), np.zeros(full.nv)
        q_full[full.idx_qs[jid]:full.idx_qs[jid] + 2] = np.cos(angle), np.sin(angle)
        for k, i in enumerate((1, 3, 4, 5, 6, 7)):
            j = full.getJointId(f"joint{i}")
            q_full[full.idx_qs[j]], v_full[full.idx_vs[j]], a_full[full.idx_vs[j]] = q[k], dq[k], ddq[k]
        tau_full = pin.rnea(full, data, q_full, v_full, a_full)[kept]
        _close(arm.inverse_dynamics(q, dq, ddq) - arm.friction(dq), tau_full, "locked continuous joint vs full rnea")
        worst_gap = max(worst_gap, float(np.max(np.abs(at_zero.gravity(q) - arm.gravity(q)))))
    assert worst_gap > 0.1  # the angle matters here (N m): locking at 0 would fail the checks above


def test_names_are_physical():
    arm = from_urdf(shipped_urdf("planar3"), friction={"joint2": (0.2, 0.1)})
    assert arm.parameter_names[:10] == ("link1.m", "link1.mx", "link1.my", "link1.mz", "link1.Ixx", "link1.Ixy",
                                        "link1.Iyy", "link1.Ixz", "link1.Iyz", "link1.Izz")
    assert arm.parameter_names[-6:] == ("joint1.fv", "joint2.fv", "joint3.fv", "joint1.fc", "joint2.fc", "joint3.fc")
    params = arm.parameter_dict()
    assert params["link1.m"] == 1.5 and params["link1.mx"] == pytest.approx(0.3) and params["joint2.fv"] == 0.2


def test_bad_input_names_the_file_or_the_joint(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/></joint>")
    with pytest.raises(ParameterError, match="path"):
        from_urdf(bad)
    with pytest.raises(ParameterError, match="path"):
        from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(ParameterError, match="fixed: no movable joint 'elbow'"):
        from_urdf(shipped_urdf("planar3"), fixed={"elbow": 0.0})
    with pytest.raises(ParameterError, match="joints: no movable joint"):
        from_urdf(shipped_urdf("planar3"), joints=["joint9"])
    with pytest.raises(ParameterError, match="fixed: joint3 = 4 rad is outside its limits"):
        from_urdf(shipped_urdf("planar3"), fixed={"joint3": 4.0})
    slider = tmp_path / "slider.urdf"
    slider.write_text(shipped_urdf("planar3").read_text().replace('name="joint3" type="revolute"', 'name="joint3" type="prismatic"'))
    with pytest.raises(ParameterError, match="joints: joint 'joint3' is"):
        from_urdf(slider)
    with pytest.raises(ParameterError, match="friction"):
        from_urdf(shipped_urdf("planar3"), friction={"joint1": (-1.0, 0.0)})


@pytest.mark.parametrize("name", SHIPPED)
def test_the_bias_kernel_is_c_dq_plus_g_plus_f(name):
    from adaptarm.models import tree as T

    n = from_urdf(shipped_urdf(name)).n_joints
    arm = from_urdf(shipped_urdf(name), friction={"joint1": (0.3, 0.2)})
    for q, dq, _ in _states(n):
        _close(T.tree_bias(arm.theta, q, dq), arm.coriolis(q, dq) @ dq + arm.gravity(q) + arm.friction(dq), "bias")


def test_the_readme_example_runs_compiled_and_agrees_with_python():
    """The README's *Your own arm* block, as printed, on the compiled engine; its first samples on
    the Python engine give the same states."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text[text.index("## Your own arm, from a URDF file"):]
    start = section.index("```python\n") + len("```python\n")
    namespace: dict = {}
    exec(section[start: section.index("```", start)], namespace)  # noqa: S102 - our own README
    res = namespace["res"]
    assert res.meta["engine"] == "compiled" or pytest.importorskip("numba") is None
    import adaptarm as aa

    short = aa.simulate(namespace["arm"], namespace["ctrl"], aa.SmoothSine(amplitude=[0.3] * 7, omega=1.0, c=0.3),
                        aa.ConstantEffectiveness([-0.5] * 7), q0=[0.0] * 7,
                        options=aa.SimulationOptions(t_final=0.05, engine="python"))
    np.testing.assert_allclose(short.q, res.q[: short.q.shape[0]], rtol=1e-9, atol=1e-12)
    assert max(res.metrics.max_error_deg) < 1.0  # PAC tracks the arm it knows exactly


def test_the_shipped_two_link_urdf_is_the_thesis_arm():
    """Two routes to the chapter 4 arm: its URDF through the tree kernels, and the hand-derived
    p1, p2, p3 kernels, give the same M, C, G, F and inverse dynamics."""
    from adaptarm.models import two_link_imi

    tree, lumped = from_urdf(shipped_urdf("two_link")), two_link_imi()
    assert tree.parameter_dict()["joint1.fv"] == 5.3 and tree.parameter_dict()["joint2.fv"] == 1.1  # <dynamics>
    for q, dq, ddq in _states(2):
        for what, a, b in (("M", tree.inertia(q), lumped.inertia(q)), ("C", tree.coriolis(q, dq), lumped.coriolis(q, dq)),
                           ("G", tree.gravity(q), lumped.gravity(q)), ("F", tree.friction(dq), lumped.friction(dq)),
                           ("ID", tree.inverse_dynamics(q, dq, ddq), lumped.inverse_dynamics(q, dq, ddq))):
            _close(a, b, what)


@pytest.mark.parametrize("locked", [False, True])
def test_the_shipped_qarm_urdf_is_the_first_principles_qarm(locked):
    """Two routes to the QArm: its URDF (written from qarm.md, DH offsets folded into the joint
    frames) through the tree kernels, and the sympy-derived kernels; locking the base and wrist at 0
    gives the thesis's shoulder/elbow model."""
    from adaptarm.models import qarm, qarm_shoulder_elbow

    if locked:
        tree = from_urdf(shipped_urdf("qarm"), fixed={"base": 0.0, "wrist": 0.0}, coulomb_width=0.0)
        derived = qarm_shoulder_elbow()
    else:
        tree, derived = from_urdf(shipped_urdf("qarm"), coulomb_width=0.0), qarm()
    assert tree.n_joints == derived.n_joints
    for q, dq, ddq in _states(tree.n_joints, count=12):
        for what, a, b in (("M", tree.inertia(q), derived.inertia(q)),
                           ("C", tree.coriolis(q, dq), derived.coriolis(q, dq)),
                           ("G", tree.gravity(q), derived.gravity(q)), ("F", tree.friction(dq), derived.friction(dq)),
                           ("ID", tree.inverse_dynamics(q, dq, ddq), derived.inverse_dynamics(q, dq, ddq))):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=what)
        # and the regressors, each times its own parameters (different layouts, same torques)
        np.testing.assert_allclose(tree.regressor(q, dq, ddq) @ tree.parameters,
                                   derived.regressor(q, dq, ddq) @ derived.parameters + derived.friction(dq),
                                   rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("estimated", [True, False])
def test_rotor_inertia_is_pinocchios_armature_and_a_regressor_column_when_estimated(estimated):
    """Rotor inertias (armature) on M's diagonal equal Pinocchio's ``model.armature`` in crba and rnea;
    estimated, each is a regressor column ``ddq_i`` named ``<joint>.Ia``; known, it stays outside the
    regressor (a ``regressor_excludes`` entry) and the regressor covers the rest."""
    ia = {"joint1": 0.3, "joint2": 0.25, "joint4": 0.1, "joint7": 0.02}
    arm = from_urdf(shipped_urdf("arm7"), rotor_inertia=ia, estimate_rotor_inertia=estimated)
    model, data = _pin("arm7")
    model.armature = np.array([ia.get(f"joint{i + 1}", 0.0) for i in range(7)])
    assert ("joint2.Ia" in arm.parameter_names) == estimated and arm.n_parameters == (13 if estimated else 12) * 7
    if estimated:
        assert arm.parameter_dict()["joint2.Ia"] == 0.25 and arm.parameter_dict()["joint3.Ia"] == 0.0
    for q, dq, ddq in _states(7):
        m_pin = pin.crba(model, data, q)
        _close(arm.inertia(q), np.triu(m_pin) + np.triu(m_pin, 1).T, "M")
        _close(arm.inverse_dynamics(q, dq, ddq) - arm.friction(dq), pin.rnea(model, data, q, dq, ddq), "ID")
        rigid = arm.rigid_body()
        y = arm.regressor(q, dq, ddq)
        _close(y @ arm.parameters, rigid.inverse_dynamics(q, dq, ddq), "Y phi")
        if not estimated:  # the known rotor inertias are what the regressor leaves out
            _close(arm.inverse_dynamics(q, dq, ddq) - y @ arm.parameters, model.armature * ddq, "Ia ddq")



@pytest.mark.parametrize("name", SHIPPED)
def test_articulated_body_forward_dynamics_equals_pinocchio_aba_and_the_mass_matrix_solve(name):
    """The tree's forward dynamics (articulated-body algorithm, no M formed) against Pinocchio's
    ``aba`` with the same armature, and against ``M^-1 (tau - C dq - G - F)`` from adaptarm's own
    mass matrix and Newton-Euler bias, with friction and rotor inertias on."""
    from adaptarm.models import tree as T
    from adaptarm.models.base import spd_solve

    n = from_urdf(shipped_urdf(name)).n_joints
    ia = {f"joint{i + 1}": 0.05 * (i + 1) for i in range(n)}
    arm = from_urdf(shipped_urdf(name), rotor_inertia=ia,
                    friction={f"joint{i + 1}": (0.1 * (i + 1), 0.05 * (i + 1)) for i in range(n)})
    model, data = _pin(name)
    model.armature = np.array([ia[f"joint{i + 1}"] for i in range(n)])
    for q, dq, tau in _states(n):
        ddq = arm.forward_dynamics(q, dq, tau)
        _close(ddq, pin.aba(model, data, q, dq, tau - arm.friction(dq)), "ABA vs pinocchio.aba")
        solve = spd_solve(T.tree_inertia(arm.theta, q), tau - T.tree_bias(arm.theta, q, dq))
        _close(ddq, solve, "ABA vs M^-1 (tau - b)")
        _close(arm.inverse_dynamics(q, dq, ddq), tau, "ID(FD(tau))")


def test_the_forward_dynamics_kernel_compiles_and_agrees_with_python():
    numba = pytest.importorskip("numba")
    from adaptarm._kernel import enable_numba
    from adaptarm.models import tree as T

    enable_numba()
    arm = from_urdf(shipped_urdf("arm7"), rotor_inertia={"joint3": 0.2})
    compiled = numba.njit(lambda th, q, dq, tau: T.tree_forward_dynamics(th, q, dq, tau))
    for q, dq, tau in _states(7, count=3):
        np.testing.assert_allclose(compiled(arm.theta, q, dq, tau), T.tree_forward_dynamics(arm.theta, q, dq, tau),
                                   rtol=1e-12, atol=1e-12)

def test_bad_rotor_inertia_names_the_joint():
    with pytest.raises(ParameterError, match="rotor_inertia.*joint9"):
        from_urdf(shipped_urdf("arm7"), rotor_inertia={"joint9": 0.1})
    for bad in (-0.1, float("nan"), True, "0.1"):
        with pytest.raises(ParameterError, match="rotor_inertia.*joint2"):
            from_urdf(shipped_urdf("arm7"), rotor_inertia={"joint2": bad})


LINK2 = ('<mass value="3.7449705973382854"/>', 'ixx="0.036831476323119783" ixy="0" ixz="0" iyy="0.036831476323119783" '
         'iyz="0" izz="0.071662952646239564"')


@pytest.mark.parametrize(("old", "new", "says"), [
    ('izz="0.071662952646239564"', 'izz="nan"', "izz = 'nan'"),
    ('<mass value="3.7449705973382854"/>', '<mass value="nan"/>', "mass = 'nan'"),
    ('<mass value="3.7449705973382854"/>', '<mass value="-1.0"/>', "mass = -1 kg"),
    ('<mass value="3.7449705973382854"/>', '<mass value="inf"/>', "mass = 'inf'"),
    ('izz="0.071662952646239564"', 'izz="0.5"', "triangle inequality"),
    ('ixx="0.036831476323119783"', 'ixx="-0.036831476323119783"', "not positive semi-definite"),
    ('<origin xyz="0.18 0 0"/>', '<origin xyz="0.18 nan 0"/>', "inertial origin xyz"),
])
def test_a_urdf_link_no_body_can_have_is_refused_naming_it(tmp_path, old, new, says):
    text = shipped_urdf("two_link").read_text()
    assert text.count(old) == 1
    bad = tmp_path / "bad.urdf"
    bad.write_text(text.replace(old, new))
    with pytest.raises(ParameterError, match="link 'link2'") as err:
        from_urdf(bad)
    assert says in str(err.value) and err.value.parameter == "path"
