"""The generated QArm kernels against their sympy derivation, and the thesis's printed equations."""

import numpy as np
import pytest
import sympy as sp

from adaptarm.models import _qarm_generated as gen
from adaptarm.models.qarm import RIGID_BODY_VALUES
from adaptarm.models.qarm_derivation import PARAM_NAMES_4, discrepancies, qarm_symbolic


@pytest.fixture(scope="module")
def sym2():
    return qarm_symbolic(2)


def test_generated_two_joint_kernels_match_sympy(sym2, rng):
    p = np.array([RIGID_BODY_VALUES[k] for k in PARAM_NAMES_4])
    p[PARAM_NAMES_4.index("m_L")] = 0.3
    args = (sym2.theta, sym2.dtheta, sym2.ddtheta, tuple(sym2.params.values()))
    fns = {name: sp.lambdify(args, getattr(sym2, name), "numpy") for name in ("inertia", "coriolis", "gravity", "regressor")}
    for _ in range(20):
        th, dth, ddth = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2)
        call = (th, dth, ddth, p)
        np.testing.assert_allclose(gen.qarm2_inertia(p, th), fns["inertia"](*call), rtol=1e-13)
        np.testing.assert_allclose(gen.qarm2_coriolis(p, th, dth), fns["coriolis"](*call), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(gen.qarm2_gravity(p, th), np.ravel(fns["gravity"](*call)), rtol=1e-13)
        np.testing.assert_allclose(gen.qarm2_regressor(p, th, dth, ddth), fns["regressor"](*call), rtol=1e-13, atol=1e-14)


def test_printed_equations_discrepancies(sym2):
    """Each known error of qarm.md, confirmed (or not) by printed minus derived."""
    d = discrepancies()
    pr = sym2.params
    l2, l3, lc4, m4, ml = pr["lambda2"], pr["lambda3"], pr["lc4"], pr["m4"], pr["m_L"]
    t3 = sym2.theta[1]
    dd2, dd3 = sym2.ddtheta
    d2, d3 = sym2.dtheta
    # tau2: M22's m4 term, M23's load sign, the missing m4 Coriolis term, and the load's dth3^2 sign
    expected2 = (2 * dd2 * l2 * m4 * (l3 - lc4) * (1 + sp.sin(t3)) + 2 * dd3 * l3 * ml * (l2 * sp.sin(t3) - l3)
                 + 2 * d2 * d3 * l2 * m4 * (l3 - lc4) * sp.cos(t3) + 2 * d3**2 * l2 * l3 * ml * sp.cos(t3))
    assert sp.simplify(d["tau2 (2.5)"] - expected2) == 0
    # tau3: M23's load sign again, and the missing m4 dth2^2 term; gravity agrees
    expected3 = 2 * dd2 * l3 * ml * (l2 * sp.sin(t3) - l3) - d2**2 * l2 * m4 * (l3 - lc4) * sp.cos(t3)
    assert sp.simplify(d["tau3 (2.7)"] - expected3) == 0
    # the regressor: only the m3 and m4 columns differ (angle subscripts, and the m4 errors above)
    assert {k.split("]")[0] for k in d if k.startswith("Y")} == {"Y[1, m3", "Y[1, m4", "Y[2, m3", "Y[2, m4"}
    g = pr["g"]
    assert sp.simplify(d["Y[2, m3] (3.7)-(3.11)"] - g * pr["lc3"] * (sp.sin(t3) - sp.sin(sym2.theta[0] + t3))) == 0


def test_generated_file_is_up_to_date():
    """``_qarm_generated.py`` is exactly what the derivation generates (nobody edited it by hand)."""
    from adaptarm.models.qarm_derivation import GENERATED, generate

    assert generate() == GENERATED.read_text()


@pytest.mark.parametrize("joints", [2, 4])
def test_regressor_into_form_matches_the_dh_kernel(joints, rng):
    """``qarm*_regressor_into`` (hardware angles, nothing allocated) equals the DH-angle kernel at the DH
    angles of the same state, in Python and compiled; it is the allocation-free form of the model's
    regressor that the compiled loop calls."""
    import importlib

    from adaptarm._kernel import into_form_of

    qarm_module = importlib.import_module("adaptarm.models.qarm")
    model = qarm_module.qarm_shoulder_elbow() if joints == 2 else qarm_module.qarm()
    pure = model.kernels.regressor
    into = getattr(gen, f"qarm{joints}_regressor_into")
    assert into_form_of(pure) is into
    dh = getattr(qarm_module, f"_dh{joints}")
    theta = np.asarray(model.theta, float)
    for _ in range(10):
        q, dq, ddq = rng.uniform(-2, 2, joints), rng.uniform(-2, 2, joints), rng.uniform(-5, 5, joints)
        ref = getattr(gen, f"qarm{joints}_regressor")(theta, dh(theta, q), dq, ddq)
        for fn in (into, into.py_func if hasattr(into, "py_func") else into):
            y = np.full(ref.shape, np.nan)
            fn(theta, q, dq, ddq, y)
            np.testing.assert_allclose(y, ref, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(pure(theta, q, dq, ddq), ref, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("joints", [2, 4])
def test_inertia_into_form_is_the_dh_kernel_plus_the_rotor_inertias(joints, rng):
    """``M(q)`` in the hardware's angles, into an array (the form the loop records with), equals the DH-angle
    kernel at the DH angles plus the reflected rotor inertias on the diagonal; the model's pure kernel too."""
    import importlib

    from adaptarm._kernel import into_form_of

    qarm_module = importlib.import_module("adaptarm.models.qarm")
    model = qarm_module.qarm_shoulder_elbow(rotor_inertia=True) if joints == 2 else qarm_module.qarm(rotor_inertia=True)
    theta = np.asarray(model.theta, float)
    names = qarm_module.THETA_NAMES_2 if joints == 2 else qarm_module.THETA_NAMES_4
    ids = (2, 3) if joints == 2 else (1, 2, 3, 4)
    jr = np.array([theta[names.index(f"jr{j}")] for j in ids])
    assert np.any(jr > 0)  # the diagonal terms are exercised
    into = into_form_of(model.kernels.inertia)
    dh = getattr(qarm_module, f"_dh{joints}")
    for _ in range(10):
        q = rng.uniform(-2, 2, joints)
        ref = getattr(gen, f"qarm{joints}_inertia")(theta, dh(theta, q)) + np.diag(jr)
        out = np.full((joints, joints), np.nan)
        into(theta, q, out)
        np.testing.assert_allclose(out, ref, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(model.kernels.inertia(theta, q), ref, rtol=1e-14, atol=1e-15)
