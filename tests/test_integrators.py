"""RK4: measured convergence order against the exact solution of a linear system (expm)."""

import numpy as np
from scipy.linalg import expm

from adaptarm.simulation import rk4_step

A = np.array([[0.0, 1.0], [-4.0, -0.4]])
B = np.array([0.0, 1.0])
U = 0.7


def rhs(t, x, u):
    return A @ x + B * u


def exact(x0, t):
    # x(t) = e^{At} x0 + A^{-1} (e^{At} - I) B u  (constant input)
    eat = expm(A * t)
    return eat @ x0 + np.linalg.solve(A, (eat - np.eye(2)) @ B * U)


def error(h, t_end=2.0):
    x = np.array([1.0, 0.0])
    steps = int(round(t_end / h))
    for k in range(steps):
        x = rk4_step(rhs, k * h, x, h, U)
    return np.max(np.abs(x - exact(np.array([1.0, 0.0]), t_end)))


def test_rk4_convergence_order_is_four():
    hs = [0.1, 0.05, 0.025, 0.0125]
    errs = [error(h) for h in hs]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.15), orders


def test_rk4_time_dependent_rhs():
    # dx/dt = cos t, x(0) = 0 -> sin t; checks the stage times
    f = lambda t, x: np.array([np.cos(t)])  # noqa: E731
    h, x = 0.01, np.array([0.0])
    for k in range(100):
        x = rk4_step(f, k * h, x, h)
    assert abs(x[0] - np.sin(1.0)) < 1e-10
