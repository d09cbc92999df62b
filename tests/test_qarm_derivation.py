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
