"""The pure kernels compile under numba's nopython mode and agree with Python to round-off.

This is what lets a compiled engine reuse the very same laws instead of re-typing them.
"""

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from adaptarm._kernel import enable_numba  # noqa: E402
from adaptarm.laws import kernels as K  # noqa: E402
from adaptarm.models import two_link as TL  # noqa: E402
from adaptarm.trajectories.trajectories import smooth_sine_kernel  # noqa: E402

enable_numba()  # the kernels register with numba when it is first needed; here it is
njit = numba.njit(cache=False)


def test_model_kernels_compile_and_agree(rng):
    theta = np.array([3.473, 0.193, 0.242, 5.3, 1.1])
    for fn in (TL.two_link_inertia, TL.two_link_gravity):
        c = njit(fn)
        for _ in range(20):
            q = rng.uniform(-3, 3, 2)
            np.testing.assert_allclose(c(theta, q), fn(theta, q), rtol=1e-15, atol=1e-15)
    cc, cf = njit(TL.two_link_coriolis), njit(TL.two_link_friction)
    cy = njit(TL.two_link_regressor)
    for _ in range(20):
        q, dq, ddq = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(cc(theta, q, dq), TL.two_link_coriolis(theta, q, dq), rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(cf(theta, dq), TL.two_link_friction(theta, dq), rtol=1e-15)
        np.testing.assert_allclose(cy(theta, q, dq, ddq), TL.two_link_regressor(theta, q, dq, ddq), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("law", ["sac", "bac", "pac", "pd"])
@pytest.mark.parametrize("sign", [K.SIGN_PROOF, K.SIGN_AS_PRINTED])
def test_law_kernels_compile_and_agree(arm, rng, law, sign):
    from adaptarm.laws import BAC, PAC, PD, SAC

    from .conftest import CH4_BOUNDS, CH4_GAINS

    est = dict(gamma_delta=25.0, update_sign="proof" if sign > 0 else "as_printed", **CH4_BOUNDS)
    ctrl = {"sac": lambda: SAC(arm, **CH4_GAINS), "bac": lambda: BAC(arm, **est, **CH4_GAINS),
            "pac": lambda: PAC(arm, **est, **CH4_GAINS), "pd": lambda: PD(arm, kp=15.0, kd=10.0)}[law]()
    compiled_law, compiled_advance = njit(ctrl.law_kernel), njit(ctrl.advance_kernel)
    params = ctrl.kernel_parameters()
    for _ in range(20):
        x = ctrl.init() + 0.01 * rng.normal(size=ctrl.n_state)
        args = (params, x, rng.normal(size=2), rng.normal(size=2), rng.normal(size=(2, 5)))
        for a, b in zip(compiled_law(*args), ctrl.law_kernel(*args), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)
        dx = ctrl.law_kernel(*args)[1]
        for a, b in zip(compiled_advance(params, x, dx, 1e-3, ctrl.n_delta),
                        ctrl.advance_kernel(params, x, dx, 1e-3, ctrl.n_delta), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)


def test_bounded_steps_and_trajectory_compile_and_agree(rng):
    lo, hi = np.array([-0.77]), np.array([-0.5])
    lo2, hi2 = np.array([-0.77, 0.2]), np.array([-0.5, 0.6])
    for fn in (K.clipped_euler_step,):
        c = njit(fn)
        for _ in range(50):
            x = np.array([0.3, rng.uniform(-0.77, -0.5)])
            dx = np.array([1.0, rng.normal(0, 100)])
            for a, b in zip(c(x, dx, 0.01, 1, lo, hi), fn(x, dx, 0.01, 1, lo, hi), strict=True):
                np.testing.assert_allclose(a, b, rtol=1e-14)
    for fn in (K.bounded_from_log_odds, K.log_odds_of_bounded):
        c = njit(fn)
        for _ in range(20):
            v = rng.uniform(-40, 40, 2) if fn is K.bounded_from_log_odds else rng.uniform(lo2, hi2)
            np.testing.assert_allclose(c(v, lo2, hi2), fn(v, lo2, hi2), rtol=1e-14)
    c = njit(smooth_sine_kernel)
    args = (np.array([0.7, 1.2]), np.array([1.0, 1.0]), np.array([0.3, 0.3]), np.zeros(2))
    for t in rng.uniform(0, 30, 20):
        for a, b in zip(c(t, *args), smooth_sine_kernel(t, *args), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)


def test_spd_solve_matches_lapack_and_refuses_indefinite_matrices(rng):
    from adaptarm.models.base import spd_solve

    c = njit(spd_solve)
    for n in (1, 2, 4, 7):
        for _ in range(10):
            a = rng.normal(size=(n, n))
            m = a @ a.T + n * np.eye(n)
            b = rng.normal(size=n)
            want = np.linalg.solve(m, b)
            np.testing.assert_allclose(spd_solve(m, b), want, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(c(m, b), want, rtol=1e-12, atol=1e-12)
    assert np.all(np.isnan(c(np.array([[1.0, 2.0], [2.0, 1.0]]), np.ones(2))))  # indefinite: NaN, not a number


@pytest.mark.parametrize("shape", [(2, 2), (2, 5), (4, 11), (3, 1)])
def test_compiled_matrix_vector_products_equal_numpy(rng, shape):
    from adaptarm._kernel import matvec, rmatvec

    a = rng.normal(size=shape)
    x, y = rng.normal(size=shape[1]), rng.normal(size=shape[0])
    both = njit(lambda a, x, y: (matvec(a, x), rmatvec(a, y)))
    got_ax, got_aty = both(a, x, y)
    np.testing.assert_allclose(got_ax, a @ x, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(got_aty, a.T @ y, rtol=1e-13, atol=1e-14)
    np.testing.assert_array_equal(matvec(a, x), a @ x)  # plain Python: numpy itself
    sliced = np.asfortranarray(a)[:, : shape[1]]  # a non-contiguous layout too
    np.testing.assert_allclose(both(sliced, x, y)[0], a @ x, rtol=1e-13, atol=1e-14)
