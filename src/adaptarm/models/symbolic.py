"""Symbolic derivation of manipulator dynamics (sympy), used to derive and check the numeric kernels.

Nothing here runs at simulation time: the tests lambdify these expressions and compare them with
the hand-optimised kernels, so each numeric model has an independent symbolic twin.

The Coriolis matrix is built from the Christoffel symbols of the first kind,
``C_ij = sum_k c_ijk dq_k`` with ``c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2``, which makes
``dM/dt - 2C`` skew-symmetric; the regressor is the Jacobian of the inverse dynamics with respect to
the parameter vector (exact because the dynamics are linear in those parameters).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import sympy as sp


@dataclass(frozen=True)
class SymbolicDynamics:
    """Symbolic M, C, G, F and regressor Y of an arm, with the symbols they use."""

    q: tuple[sp.Symbol, ...]
    dq: tuple[sp.Symbol, ...]
    ddq: tuple[sp.Symbol, ...]
    phi: tuple[sp.Symbol, ...]
    inertia: sp.Matrix
    coriolis: sp.Matrix
    gravity: sp.Matrix
    friction: sp.Matrix
    regressor: sp.Matrix

    def inverse_dynamics(self) -> sp.Matrix:
        ddq = sp.Matrix(self.ddq)
        dq = sp.Matrix(self.dq)
        return self.inertia * ddq + self.coriolis * dq + self.gravity + self.friction

    def lambdify(self, name: str, extra: tuple[sp.Symbol, ...] = ()) -> Any:
        """A NumPy function of (q, dq, ddq, phi, *extra) for one of the matrices."""
        expr = getattr(self, name)
        return sp.lambdify((self.q, self.dq, self.ddq, self.phi, *extra), expr, "numpy")


def christoffel_coriolis(inertia: sp.Matrix, q: tuple[sp.Symbol, ...], dq: tuple[sp.Symbol, ...]) -> sp.Matrix:
    """Coriolis matrix from the Christoffel symbols of ``inertia``."""
    n = len(q)
    c = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            c[i, j] = sp.simplify(
                sum(
                    sp.Rational(1, 2)
                    * (sp.diff(inertia[i, j], q[k]) + sp.diff(inertia[i, k], q[j]) - sp.diff(inertia[j, k], q[i]))
                    * dq[k]
                    for k in range(n)
                )
            )
    return c


def regressor_of(tau: sp.Matrix, phi: tuple[sp.Symbol, ...]) -> sp.Matrix:
    """Regressor Y with Y phi = tau, checked to be exact (tau linear in phi)."""
    y = tau.jacobian(sp.Matrix(phi))
    residual = sp.simplify(y * sp.Matrix(phi) - tau)
    if residual != sp.zeros(*residual.shape):
        raise ValueError("the dynamics are not linear in the chosen parameters")
    return y.applyfunc(sp.simplify)


def two_link_imi() -> SymbolicDynamics:
    """The chapter 4 two-link planar arm (IMI direct-drive model, no gravity, viscous friction).

    Only the inertia matrix is taken from the thesis; C is derived from it, and the regressor for
    phi = [p1, p2, p3, fd1, fd2] is the Jacobian of the resulting inverse dynamics.
    """
    q = sp.symbols("q1 q2", real=True)
    dq = sp.symbols("dq1 dq2", real=True)
    ddq = sp.symbols("ddq1 ddq2", real=True)
    p1, p2, p3, fd1, fd2 = phi = sp.symbols("p1 p2 p3 fd1 fd2", real=True)
    c2 = sp.cos(q[1])
    m = sp.Matrix([[p1 + 2 * p3 * c2, p2 + p3 * c2], [p2 + p3 * c2, p2]])
    c = christoffel_coriolis(m, q, dq)
    g = sp.zeros(2, 1)
    f = sp.Matrix([fd1 * dq[0], fd2 * dq[1]])
    tau = m * sp.Matrix(ddq) + c * sp.Matrix(dq) + g + f
    return SymbolicDynamics(q, dq, ddq, phi, m, c, g, f, regressor_of(tau, phi))


if __name__ == "__main__":  # print the derived expressions that two_link.py implements
    dyn = two_link_imi()
    for label in ("inertia", "coriolis", "regressor"):
        print(label)
        sp.pprint(getattr(dyn, label))
