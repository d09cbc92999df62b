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
from pathlib import Path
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


def forward_dynamics_into_source(name: str, args: str, inertia: sp.Matrix, bias: sp.Matrix,
                                 subs: dict[sp.Symbol, str], tau: tuple[sp.Symbol, ...]) -> str:
    """Scalar source of ``name(args)``: ``out = M^-1 (tau - bias)`` for a symbolic ``M`` (n x n) and
    ``bias`` (n), with no array allocated.

    The entries of ``M`` (lower triangle) and of ``tau - bias`` share one common-subexpression
    elimination; the solve is :func:`adaptarm.models.base.spd_solve`'s Cholesky factorisation unrolled
    into scalars, operation for operation (NaN everywhere where ``M`` is not positive definite), so
    that the generated kernel differs from the array path only in how the entries are computed.
    ``subs`` maps the symbols to source text (``p1`` -> ``theta[0]``); ``tau`` are the symbols of the
    torque argument.
    """
    from sympy.printing.numpy import NumPyPrinter

    n = inertia.shape[0]
    printer = NumPyPrinter()
    lower = [inertia[i, j] for i in range(n) for j in range(i + 1)]
    rhs = [tau[i] - bias[i] for i in range(n)]
    replacements, reduced = sp.cse(lower + rhs, symbols=sp.numbered_symbols("x"), optimizations="basic")
    lines = [f"def {name}({args}):"]
    free = set().union(*(e.free_symbols for e in lower + rhs))
    lines += [f"    {sym} = {text}" for sym, text in subs.items() if sym in free]
    lines += [f"    {sym} = {printer.doprint(expr)}" for sym, expr in replacements]
    k = 0
    for i in range(n):
        for j in range(i + 1):
            lines.append(f"    a{i}{j} = {printer.doprint(reduced[k])}")
            k += 1
    lines += [f"    b{i} = {printer.doprint(reduced[len(lower) + i])}" for i in range(n)]
    for j in range(n):  # L L^T = M, column by column (spd_solve's order)
        terms = "".join(f" - l{j}{k} * l{j}{k}" for k in range(j))
        lines += [f"    s = a{j}{j}{terms}", "    if not s > 0.0:"]
        lines += [f"        out[{i}] = np.nan" for i in range(n)]
        lines += ["        return", f"    l{j}{j} = np.sqrt(s)"]
        for i in range(j + 1, n):
            terms = "".join(f" - l{i}{k} * l{j}{k}" for k in range(j))
            lines.append(f"    l{i}{j} = (a{i}{j}{terms}) / l{j}{j}")
    for i in range(n):  # L y = b
        terms = "".join(f" - l{i}{k} * y{k}" for k in range(i))
        lines.append(f"    y{i} = (b{i}{terms}) / l{i}{i}")
    for i in range(n - 1, -1, -1):  # L^T x = y
        terms = "".join(f" - l{k}{i} * dd{k}" for k in range(i + 1, n))
        lines.append(f"    dd{i} = (y{i}{terms}) / l{i}{i}")
    lines += [f"    out[{i}] = dd{i}" for i in range(n)]
    return "\n".join(lines).replace("numpy.", "np.")


TWO_LINK_GENERATED = Path(__file__).with_name("_two_link_generated.py")


def generate_two_link() -> str:
    """Source of ``_two_link_generated.py``: the two-link arm's plant kernel, from :func:`two_link_imi`."""
    dyn = two_link_imi()
    tau = sp.symbols("tau1 tau2", real=True)
    subs = {**{v: f"theta[{i}]" for i, v in enumerate(dyn.phi)}, **{v: f"q[{i}]" for i, v in enumerate(dyn.q)},
            **{v: f"dq[{i}]" for i, v in enumerate(dyn.dq)}, **{v: f"tau[{i}]" for i, v in enumerate(tau)}}
    bias = dyn.coriolis * sp.Matrix(dyn.dq) + dyn.gravity + dyn.friction
    body = forward_dynamics_into_source("two_link_forward_dynamics_into", "theta, q, dq, tau, out", dyn.inertia,
                                        bias, subs, tau)
    return "\n".join([
        *generated_header("adaptarm.models.symbolic", [
            "The two-link arm's accelerations ``M^-1 (tau - C dq - F)`` as scalar code from the sympy derivation",
            "(:func:`adaptarm.models.symbolic.two_link_imi`); ``theta = (p1, p2, p3, fd1, fd2)``.  The tests",
            "compare it with the array kernels and with the derivation."]),
        "",
        "@kernel",
        body,
        "",
    ])


def generated_header(generator: str, description: list[str]) -> list[str]:
    """The opening lines of a generated kernel module: its docstring (who generates it, what it holds)
    and its imports."""
    return [f'"""Generated by ``python -m {generator}``: do not edit.', "", *description, '"""', "",
            "# ruff: noqa", "import numpy as np", "", "from .._kernel import kernel", ""]


if __name__ == "__main__":  # print the derived expressions that two_link.py implements; write the generated kernel
    dyn = two_link_imi()
    for label in ("inertia", "coriolis", "regressor"):
        print(label)
        sp.pprint(getattr(dyn, label))
    TWO_LINK_GENERATED.write_text(generate_two_link())
    print(f"wrote {TWO_LINK_GENERATED}")
