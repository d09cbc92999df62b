"""X of (3.28) for the chapter 4 two-link arm, written once for every kind of number in
:mod:`adaptarm.certify.balls` (floats, ``arb`` balls, derivatives of either, exact polynomials).

The arm (:mod:`adaptarm.models.two_link`), with ``c = cos q2``, ``s = sin q2``, ``theta = (p1, p2,
p3, fd1, fd2)``, horizontal (G = 0)::

    M = [[p1 + 2 p3 c, p2 + p3 c], [p2 + p3 c, p2]]
    C = p3 s [[-dq2, -(dq1 + dq2)], [dq1, 0]]
    F = [fd1 dq1, fd2 dq2]

and X as a function of the desired state ``(qd, dqd, ddqd)`` and the errors ``(e, r)``: with ``de = r -
mu e``, ``q = qd - e`` and ``dq = dqd - de``::

    X = M(q) (ddqd + mu de) + C(q, dq) (dqd + mu e) + F(dq) - Yd(qd, dqd, ddqd) phi        (3.28)

``Yd phi`` uses the regressor of the model (written out again below) and the model's regressor
parameters ``phi``, as :func:`adaptarm.analysis.lyapunov.auxiliary_term` does; the tests compare this
code with that function at random points.  The terms are separate functions so that a test can break
one (a wrong sign, a dropped Coriolis matrix) and watch the comparison and the bound change.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..models.base import KernelModel
from ..models.two_link import TWO_LINK_KERNELS

Vec = Sequence[Any]


def inertia(th: Vec, c: Any) -> tuple[tuple[Any, Any], tuple[Any, Any]]:
    """M(q) from ``c = cos q2``."""
    m11 = th[0] + 2 * th[2] * c
    m12 = th[1] + th[2] * c
    return (m11, m12), (m12, th[1])


def coriolis(th: Vec, s: Any, dq: Vec) -> tuple[tuple[Any, Any], tuple[Any, Any]]:
    """C(q, dq) from ``s = sin q2``."""
    h = th[2] * s
    return (-(h * dq[1]), -(h * (dq[0] + dq[1]))), (h * dq[0], 0)


def friction(th: Vec, dq: Vec) -> tuple[Any, Any]:
    """Viscous friction F(dq)."""
    return th[3] * dq[0], th[4] * dq[1]


def regressor_times(phi: Vec, c: Any, s: Any, dq: Vec, ddq: Vec) -> tuple[Any, Any]:
    """``Y(q, dq, ddq) phi`` with ``c = cos q2``, ``s = sin q2`` (the five-parameter regressor)."""
    y02 = c * (2 * ddq[0] + ddq[1]) - s * dq[1] * (2 * dq[0] + dq[1])
    y12 = c * ddq[0] + s * dq[0] * dq[0]
    row0 = ddq[0] * phi[0] + ddq[1] * phi[1] + y02 * phi[2] + dq[0] * phi[3]
    row1 = (ddq[0] + ddq[1]) * phi[1] + y12 * phi[2] + dq[1] * phi[4]
    return row0, row1


def auxiliary(ops: Any, th: Vec, phi: Vec, mu: Vec, qd: Vec, dqd: Vec, ddqd: Vec, e: Vec, r: Vec) -> list[Any]:
    """X of (3.28), in the arithmetic of ``ops`` (its ``cos``/``sin``; the operands' own ``+``, ``*``)."""
    de = [r[i] - mu[i] * e[i] for i in range(2)]
    dq = [dqd[i] - de[i] for i in range(2)]
    q2 = qd[1] - e[1]
    c, s = ops.cos(q2), ops.sin(q2)
    m = inertia(th, c)
    cm = coriolis(th, s, dq)
    f = friction(th, dq)
    a = [ddqd[i] + mu[i] * de[i] for i in range(2)]
    b = [dqd[i] + mu[i] * e[i] for i in range(2)]
    yd_phi = regressor_times(phi, ops.cos(qd[1]), ops.sin(qd[1]), dqd, ddqd)
    return [m[i][0] * a[0] + m[i][1] * a[1] + cm[i][0] * b[0] + cm[i][1] * b[1] + f[i] - yd_phi[i] for i in range(2)]


def applies_to(model: KernelModel) -> bool:
    """Whether ``model`` is the two-link arm this form is written for (its kernels, two joints, five
    parameters)."""
    return model.kernels is TWO_LINK_KERNELS and model.n_joints == 2 and len(model.theta) == 5 and len(model.parameters) == 5
