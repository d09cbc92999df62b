"""A certified upper bound of ``sup ||X|| / ||z||`` over a region, beside a sampled lower bound.

The premise (3.29) of the thesis's proofs is ``||X|| <= rho ||z||`` with X the auxiliary term (3.28)
and ``z = [e; r]``; with a constant rho it holds on a region exactly when ``rho >= sup ||X|| / ||z||``
there (``z != 0``).  This module bounds that supremum from above, rigorously, and from below, by
sampling.

Derivation of the upper bound
-----------------------------
Write ``w = (qd, dqd, ddqd)`` for the desired state and ``X(w, z)`` for (3.28) as a function of the
desired state and the errors (``de = r - mu e``, ``q = qd - e``, ``dq = dqd - de``).

1. *X vanishes on the trajectory*: ``X(w, 0) = M(qd) ddqd + C(qd, dqd) dqd + G(qd) + F(dqd) - Yd phi
   = 0`` for every ``w``, which is the regressor identity.  It is *proved*, not sampled: X is
   evaluated at ``z = 0`` in exact rational arithmetic (python-flint ``fmpq_mpoly``) with ``cos qd2``,
   ``sin qd2``, ``dqd`` and ``ddqd`` as free symbols and the model's parameters as the exact rationals
   of their floats; the result must be the zero polynomial.  (If it were not, ``||X|| / ||z||`` would
   be unbounded as ``z -> 0``, and no rho would do.)

2. *Mean value form*: the error box ``Z`` contains 0 and is convex, so for ``z`` in ``Z`` the segment
   ``s z``, ``0 <= s <= 1``, lies in ``Z`` and::

       X(w, z) = X(w, 0) + int_0^1 J(w, s z) z ds = A z,   A = int_0^1 J(w, s z) ds,

   with ``J = dX/dz`` (n x 2n).  The norm is convex, so ``||A||_2 <= sup_{z' in Z} ||J(w, z')||_2`` and::

       ||X(w, z)|| <= S ||z||,   S = sup_{w in W, z' in Z} ||J(w, z')||_2.

   This is (3.29) with ``rho1`` and ``rho2`` the norms of J's e- and r-columns, bounded together.  S
   bounds ``sup ||X|| / ||z||`` from above; it equals that supremum's limit at ``z -> 0`` when the box
   shrinks, and exceeds it by at most the variation of J over Z otherwise.

3. *Enclosure of S*: J is computed by forward-mode differentiation of the same code that computes X
   (:mod:`adaptarm.certify.two_link`) in ``arb`` ball arithmetic on a sub-box of ``W x Z``; every
   entry's ball contains that entry of J at every point of the sub-box.  For a ball matrix with
   midpoints C and radii R, every matrix in it has ``||A||_2 <= ||C||_2 + ||R||_F``, and ``||C||_2`` is
   bounded by proving ``t I - C C^T`` positive definite in ball arithmetic
   (:func:`adaptarm.certify.balls.spectral_norm_upper`).

4. *Branch and bound*: the box with the largest bound is bisected, along the coordinate that moves J
   the most across it (a float estimate: only the choice of split depends on it), until the largest
   bound is within ``rel_tol`` of the largest ``||J||_2`` found at a box midpoint, or ``max_boxes``
   bounds have been computed.  The certified figure is the largest bound left, a rigorous upper bound
   of S either way (a run cut short has a wider gap, not a wrong bound).

The lower bound is independent of all this: ``||X|| / ||z||`` computed with
:func:`adaptarm.analysis.lyapunov.auxiliary_term` (the model's own kernels) at seeded random points of
the region and maximised locally from the best of them (scipy's L-BFGS-B), with ``z = t u`` for ``u``
in the error box and ``t`` in ``[1e-4, 1]``, so that directions at small errors count too.  Before it
answers, :func:`ratio_bound` checks that the interval form agrees with ``auxiliary_term`` at seeded
points (to 1e-9) and that no sampled value exceeds the certified one; either failure is a
:class:`CertificationError`, never a certificate.

Interval forms of X: the two-link arm (:mod:`adaptarm.certify.two_link`) and kinematic-tree (URDF) arms
(:mod:`adaptarm.certify.tree`, :class:`TreeForm`), where the geometry is exactly orthonormal in its floats.
For tree arms each box's J is the intersection of the direct ball evaluation and a mean value form
(``J(m) + sum_k dJ/dx_k (x_k - m_k)``, second derivatives by nested forward differentiation), whose
excess width is second order in the box's width, and a box is split along the coordinate of largest
smear (``|dJ/dx_k|`` times its half-width) instead of step 4's estimate.  The stopping rule compares
with the larger of the midpoints' ``||J||_2`` and the sampled lower bound (both are lower bounds of S).

What is not certified: arms without an interval form of X (the QArm's own kernels; tree arms whose axes or
fixed rotations are not exactly orthonormal as floats, as arm7's), and regions of more than ``max_dims``
coordinates (default 15, three joints), where bisection is intractable (arm7: 35).  There the answer is the
sampled bound, labelled ``"sampled, not certified"``, with the reason.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from flint import arb, fmpq

from .._validation import FloatArray, as_diagonal
from ..analysis.lyapunov import auxiliary_term
from ..errors import ParameterError
from ..models.base import KernelModel
from . import tree, two_link
from .balls import ARB, FLOAT, POLY, AngleSymbol, Dual, ball, poly_ring, sigma_max, spectral_norm_upper, variables
from .region import Region

CERTIFIED = "certified"
SAMPLED = "sampled, not certified"
POINT_TOLERANCE = 1e-9  # interval form vs auxiliary_term at points (absolute, in N m)
# three joints (15 coordinates): planar3's default region gets a rigorous bound 13 % above the sampled figure in
# 20000 boxes (about 2.5 min on a shared 2-core machine; README); beyond, bisection is intractable
MAX_DIMS = 15


class CertificationError(RuntimeError):
    """The interval form of X cannot be trusted (it disagrees with the independent ``auxiliary_term``,
    a sampled value exceeds the certified bound, or X does not vanish at zero error): no certificate."""


def _versions() -> dict[str, str]:
    import flint
    import scipy

    return {"python-flint": str(flint.__version__), "numpy": np.__version__, "scipy": scipy.__version__}


@dataclass(frozen=True)
class RatioBound:
    """The answer of :func:`ratio_bound` for one region.

    Attributes
    ----------
    status : "certified" or "sampled, not certified"
        Whether ``upper`` is a proof.
    upper : float or None
        Certified upper bound of ``sup ||X|| / ||z||`` over the region (None when not certified).
    lower : float
        Largest ``||X|| / ||z||`` found by sampling and local maximisation (a value at a point).
    gap : float or None
        ``(upper - lower) / lower``.
    lower_at : dict
        The point of ``lower``: ``qd``, ``dqd``, ``ddqd``, ``e``, ``r``.
    jacobian_lower : float or None
        The largest ``||J||_2`` at a box midpoint, or the sampled ``lower`` if larger: what the branch
        and bound converged against.
    boxes : int
        Ball evaluations of J.
    converged : bool
        Whether ``upper <= (1 + rel_tol) jacobian_lower`` was reached within ``max_boxes``.
    method, reason : str
        How ``upper`` was obtained, and why it is missing or not converged.
    wall_s : float
        Seconds taken (all of it: checks, bound, sampling).
    """

    status: Literal["certified", "sampled, not certified"]
    upper: float | None
    lower: float
    gap: float | None
    lower_at: dict[str, list[float]]
    jacobian_lower: float | None
    boxes: int
    converged: bool
    rel_tol: float
    method: str
    reason: str
    wall_s: float
    region: Region
    versions: dict[str, str] = field(default_factory=_versions)

    @property
    def certified(self) -> bool:
        return self.status == CERTIFIED

    def to_dict(self) -> dict[str, Any]:
        """Plain values for a certificate (JSON)."""
        return {
            "quantity": "sup ||X|| / ||z|| over the region (X of (3.28), z = [e; r], z != 0)",
            "status": self.status, "upper": self.upper, "lower": self.lower, "gap": self.gap,
            "lower_at": self.lower_at, "jacobian_lower": self.jacobian_lower, "boxes": self.boxes,
            "converged": self.converged, "rel_tol": self.rel_tol, "method": self.method, "reason": self.reason,
            "wall_s": self.wall_s, "region": self.region.to_dict(), "versions": self.versions,
        }


# -- the interval form of one arm --------------------------------------------------------------------

class TwoLinkForm:
    """X and J = dX/dz of the two-link arm on a flat vector ``[qd, dqd, ddqd, e, r]`` (10 entries),
    in floats, NumPy arrays (one column per point) or ``arb`` balls."""

    n = 2
    names = tuple(f"{k}[{i}]" for k in ("qd", "dqd", "ddqd", "e", "r") for i in range(2))

    def __init__(self, model: KernelModel, mu: FloatArray, auxiliary: Any = None) -> None:
        self.model = model
        self.th = [float(x) for x in model.theta]
        self.phi = [float(x) for x in model.parameters]
        self.mu = [float(x) for x in mu]
        self.auxiliary = auxiliary or two_link.auxiliary  # the X code (a test may pass a broken one)
        self._th_b = [ARB.const(x) for x in self.th]
        self._phi_b = [ARB.const(x) for x in self.phi]
        self._mu_b = [ARB.const(x) for x in self.mu]

    def _split(self, v: Any) -> tuple[Any, Any, Any, Any, Any]:
        return v[0:2], v[2:4], v[4:6], v[6:8], v[8:10]

    def x_float(self, v: Any) -> list[Any]:
        qd, dqd, ddqd, e, r = self._split(v)
        return self.auxiliary(FLOAT, self.th, self.phi, self.mu, qd, dqd, ddqd, e, r)

    def x_balls(self, v: list[arb]) -> list[arb]:
        qd, dqd, ddqd, e, r = self._split(v)
        return self.auxiliary(ARB, self._th_b, self._phi_b, self._mu_b, qd, dqd, ddqd, e, r)

    def jacobian_balls(self, v: list[arb]) -> list[list[arb]]:
        """Balls containing ``dX_i / dz_j`` at every point of the box ``v``."""
        qd, dqd, ddqd, e, r = self._split(v)
        z = variables(list(e) + list(r), arb(0), arb(1))
        x = self.auxiliary(ARB, self._th_b, self._phi_b, self._mu_b, qd, dqd, ddqd, z[:2], z[2:])
        return [list(xi.g) for xi in x]

    def jacobian_float(self, v: Any) -> FloatArray:
        """J at points: ``v`` of shape (10,) or (10, k); returns (2, 4) or (2, 4, k)."""
        qd, dqd, ddqd, e, r = self._split(np.asarray(v, dtype=float))
        z = variables(list(e) + list(r), 0.0, 1.0)
        x = self.auxiliary(FLOAT, self.th, self.phi, self.mu, qd, dqd, ddqd, z[:2], z[2:])
        shape = np.shape(np.asarray(v)[0])
        return np.array([[np.broadcast_to(np.asarray(g, dtype=float), shape) for g in xi.g] for xi in x])

    def vanishes_at_zero_error(self) -> bool:
        """Proof that ``X(w, 0) = 0`` for every desired state (exact rational polynomials, module docstring)."""
        ring = poly_ring(("c", "s", "dqd1", "dqd2", "ddqd1", "ddqd2"))
        c, s, v1, v2, a1, a2 = ring.gens()
        zero = fmpq(0)
        th = [POLY.const(x) for x in self.th]
        phi = [POLY.const(x) for x in self.phi]
        mu = [POLY.const(x) for x in self.mu]
        x = self.auxiliary(POLY, th, phi, mu, [zero, AngleSymbol(c, s)], [v1, v2], [a1, a2], [zero, zero], [zero, zero])
        return all((ring.constant(0) + xi).is_zero() for xi in x)


class TreeForm:
    """X and J = dX/dz of a kinematic-tree (URDF) arm (:mod:`adaptarm.certify.tree`) on a flat vector
    ``[qd, dqd, ddqd, e, r]`` (5 n entries), in floats, NumPy arrays (one column per point) or ``arb`` balls.

    ``auxiliary`` is the X code (default :func:`adaptarm.certify.tree.auxiliary`; a test may pass a broken
    one), called as ``auxiliary(ops, arm, mu, qd, dqd, ddqd, e, r, desired)``.
    """

    def __init__(self, model: KernelModel, mu: FloatArray, auxiliary: Any = None) -> None:
        self.model = model
        self.n = model.n_joints
        self.names = tuple(f"{k}[{i}]" for k in ("qd", "dqd", "ddqd", "e", "r") for i in range(self.n))
        self.mu = [float(x) for x in mu]
        self.auxiliary = auxiliary or tree.auxiliary
        self.arm = tree.tree_arm(model)
        self._float = self.arm.constants(FLOAT)
        self._balls = self.arm.constants(ARB)
        self._mu_b = [ARB.const(x) for x in self.mu]

    def _split(self, v: Any) -> tuple[Any, Any, Any, Any, Any]:
        n = self.n
        return tuple(v[k * n:(k + 1) * n] for k in range(5))  # type: ignore[return-value]

    def x_float(self, v: Any) -> list[Any]:
        qd, dqd, ddqd, e, r = self._split(v)
        return [x + 0.0 * qd[0] for x in self.auxiliary(FLOAT, self._float, self.mu, qd, dqd, ddqd, e, r, True)]

    def x_balls(self, v: list[arb]) -> list[arb]:
        qd, dqd, ddqd, e, r = self._split(v)
        return [arb(0) + x for x in self.auxiliary(ARB, self._balls, self._mu_b, qd, dqd, ddqd, e, r, True)]

    def _gradients(self, x: list[Any], zero: Any) -> list[list[Any]]:
        m = 2 * self.n  # an entry that is not a Dual (an exact 0) does not depend on z
        return [list(xi.g) if isinstance(xi, Dual) else [zero] * m for xi in x]

    def jacobian_balls(self, v: list[arb]) -> list[list[arb]]:
        """Balls containing ``dX_i / dz_j`` at every point of the box ``v`` (Yd phi left out: constant in z)."""
        qd, dqd, ddqd, e, r = self._split(v)
        z = variables(list(e) + list(r), arb(0), arb(1))
        x = self.auxiliary(ARB, self._balls, self._mu_b, qd, dqd, ddqd, z[:self.n], z[self.n:], False)
        return [[arb(0) + g for g in row] for row in self._gradients(x, arb(0))]

    def jacobian_box(self, lo: FloatArray, hi: FloatArray) -> list[list[arb]]:
        """:meth:`jacobian_box_smear` without the smear."""
        return self.jacobian_box_smear(lo, hi)[0]

    def jacobian_box_smear(self, lo: FloatArray, hi: FloatArray) -> tuple[list[list[arb]], FloatArray]:
        """Balls containing ``dX_i / dz_j`` over the box ``[lo, hi]``: the intersection of the direct ball
        evaluation and the mean value form ``J(m) + sum_k dJ/dx_k(box) (x_k - m_k)`` (``m`` the midpoint;
        the second derivatives by a Dual over the box's coordinates nested around the Dual over z).  The
        direct form's excess width is first order in the box's width, the mean value form's second order.

        Also returns each coordinate's smear, ``||(|dJ/dx_k| (hi_k - lo_k) / 2)||_F``: how much of the
        enclosure's width that coordinate makes (floats; only which split to make depends on it)."""
        n, d = self.n, lo.size
        boxes = [ball(a, b) for a, b in zip(lo, hi, strict=True)]
        mid = 0.5 * (lo + hi)
        outer = variables(boxes, arb(0), arb(1), level=1)  # d/dx_k, around ...
        inner = variables(boxes[3 * n:], arb(0), arb(1), level=0)  # ... d/dz_j
        z = [Dual(inner[j], outer[3 * n + j].g, 1) for j in range(2 * n)]
        qd, dqd, ddqd = outer[:n], outer[n:2 * n], outer[2 * n:3 * n]
        x = self.auxiliary(ARB, self._balls, self._mu_b, qd, dqd, ddqd, z[:n], z[n:], False)
        at_mid = self.jacobian_balls([arb(float(c)) for c in mid])
        offsets = [boxes[k] - arb(float(mid[k])) for k in range(d)]  # x_k - m_k, whatever m's rounding

        def inner_grad(value: Any) -> list[Any]:
            return list(value.g) if isinstance(value, Dual) else [arb(0)] * (2 * n)

        smear = np.zeros(d)
        half = 0.5 * (hi - lo)
        out = []
        for i, xi in enumerate(x):
            if not isinstance(xi, Dual) or xi.level != 1:  # constant in x: its value is the direct form
                out.append(self._gradients([xi], arb(0))[0] if not isinstance(xi, Dual) else inner_grad(xi))
                continue
            direct = inner_grad(xi.v)
            slopes = [inner_grad(g) for g in xi.g]  # slopes[k][j] = d J_ij / d x_k over the box
            for k in range(d):
                smear[k] += sum(float(abs(arb(0) + sl).upper()) ** 2 for sl in slopes[k]) * half[k] ** 2
            row = []
            for j in range(2 * n):
                mv = arb(0) + at_mid[i][j]
                for k in range(d):
                    mv += slopes[k][j] * offsets[k]
                row.append((arb(0) + direct[j]).intersection(mv))
            out.append(row)
        return [[arb(0) + g for g in r] for r in out], np.sqrt(smear)

    def jacobian_float(self, v: Any) -> FloatArray:
        """J at points: ``v`` of shape (5n,) or (5n, k); returns (n, 2n) or (n, 2n, k)."""
        arr = np.asarray(v, dtype=float)
        qd, dqd, ddqd, e, r = self._split(arr)
        z = variables(list(e) + list(r), 0.0, 1.0)
        x = self.auxiliary(FLOAT, self._float, self.mu, list(qd), list(dqd), list(ddqd), z[:self.n], z[self.n:], False)
        shape = np.shape(arr[0])
        return np.array([[np.broadcast_to(np.asarray(g, dtype=float), shape) for g in row] for row in self._gradients(x, 0.0)])

    def vanishes_at_zero_error(self) -> bool:
        """Proof that ``X(w, 0) = 0`` for every desired state: X at ``e = r = 0`` in exact rational
        polynomials in ``sin qd_i``, ``cos qd_i``, ``dqd_i``, ``ddqd_i`` and ``tanh(dqd_i / w)``, reduced
        modulo ``sin^2 + cos^2 = 1`` (:func:`adaptarm.certify.tree.reduce_unit_circle`), is 0."""
        n = self.n
        if n > tree.MAX_PROOF_JOINTS:
            raise CertificationError(f"the exact proof of X(w, 0) = 0 is not attempted beyond {tree.MAX_PROOF_JOINTS} joints "
                                     f"(this arm has {n}): its polynomials grow too large")
        names = [f"{k}{i}" for i in range(n) for k in ("s", "c", "v", "a", "t")]
        ring = poly_ring(names)
        gens = ring.gens()
        s, c, v, a, t = (gens[j::5] for j in range(5))
        ops = POLY.with_tanh_symbols([(v[i], self.arm.width, t[i]) for i in range(n)])
        k = self.arm.constants(ops)
        mu = [POLY.const(x) for x in self.mu]
        zero = [0] * n
        x = self.auxiliary(ops, k, mu, [AngleSymbol(c[i], s[i]) for i in range(n)], list(v), list(a), zero, zero, True)
        pairs = [(5 * i, 5 * i + 1) for i in range(n)]
        return all(tree.reduce_unit_circle(ring.constant(0) + xi, ring, pairs).is_zero() for xi in x)


Form = TwoLinkForm | TreeForm


def interval_form(model: KernelModel, mu: FloatArray) -> Form | None:
    """The interval form of X for ``model``, or None where there is none (:func:`no_form_reason` says why)."""
    if two_link.applies_to(model):
        return TwoLinkForm(model, mu)
    if tree.unsupported(model) is None:
        return TreeForm(model, mu)
    return None


def no_form_reason(model: KernelModel) -> str:
    """Why :func:`interval_form` has no form for ``model``."""
    why = tree.unsupported(model) if tree.applies_to(model) else None
    if why is not None:
        return f"no interval form of X for model {model.name!r}: {why}"
    return (f"no interval form of X for model {model.name!r} (there is one for the two-link arm and for tree (URDF) "
            "arms of exact geometry)")


# -- branch and bound ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Search:
    upper: float
    jacobian_lower: float
    boxes: int
    converged: bool


def _split_dimension(form: Form, lo: FloatArray, hi: FloatArray) -> int:
    """The coordinate along which J changes most across the box (secant and curvature of a float J
    at the midpoint and the two faces' centres): only which split to make depends on this estimate."""
    mid = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    d = lo.size
    pts = np.repeat(mid[:, None], 2 * d + 1, axis=1)
    idx = np.arange(d)
    pts[idx, 1 + idx] += half
    pts[idx, 1 + d + idx] -= half
    j = form.jacobian_float(pts)  # (n, 2n, 2d + 1)
    j0, jp, jm = j[..., :1], j[..., 1 : d + 1], j[..., d + 1 :]
    secant = np.sqrt(np.sum((jp - jm) ** 2, axis=(0, 1)))
    curve = np.sqrt(np.sum((jp + jm - 2.0 * j0) ** 2, axis=(0, 1)))
    score = np.maximum(secant, curve)
    score[half <= 0.0] = -1.0
    if not np.any(score > 0.0):  # J does not move along any coordinate here: split the widest
        return int(np.argmax(hi - lo))
    return int(np.argmax(score))


def _box_bound(form: Form, lo: FloatArray, hi: FloatArray) -> float:
    return _box_bound_split(form, lo, hi)[0]


def _box_bound_split(form: Form, lo: FloatArray, hi: FloatArray) -> tuple[float, int | None]:
    """The box's bound of ``||J||_2``, and the coordinate to split it along where the form says (the
    largest smear of a mean value enclosure; None: :func:`_split_dimension` decides)."""
    if isinstance(form, TreeForm):
        entries, smear = form.jacobian_box_smear(lo, hi)
        smear[hi <= lo] = -1.0
        return spectral_norm_upper(entries), (int(np.argmax(smear)) if np.any(smear > 0.0) else None)
    return spectral_norm_upper(form.jacobian_balls([ball(a, b) for a, b in zip(lo, hi, strict=True)])), None


def _branch_and_bound(form: Form, lo: FloatArray, hi: FloatArray, rel_tol: float, max_boxes: int, floor: float = 0.0) -> _Search:
    """Best-first bisection (module docstring, step 4); ``floor`` is a known lower bound of the supremum
    (the sampled figure), which the stopping rule may compare with instead of the midpoints' largest ``||J||``."""
    counter = itertools.count()
    best = max(floor, sigma_max(form.jacobian_float(0.5 * (lo + hi))))
    first, hint = _box_bound_split(form, lo, hi)
    heap = [(-first, next(counter), lo, hi, hint)]
    boxes, converged = 1, False
    while True:
        top = -heap[0][0]
        if top <= best * (1.0 + rel_tol):
            converged = True
            break
        if boxes + 2 > max_boxes:
            break
        _, _, blo, bhi, hint = heapq.heappop(heap)
        k = _split_dimension(form, blo, bhi) if hint is None else hint
        cut = 0.5 * (blo[k] + bhi[k])
        for a, b in ((blo[k], cut), (cut, bhi[k])):
            clo, chi = blo.copy(), bhi.copy()
            clo[k], chi[k] = a, b
            bound, hint = _box_bound_split(form, clo, chi)
            bound = min(bound, top)  # both bound the child's J: keep the smaller
            best = max(best, sigma_max(form.jacobian_float(0.5 * (clo + chi))))
            heapq.heappush(heap, (-bound, next(counter), clo, chi, hint))
        boxes += 2
    return _Search(upper=-heap[0][0], jacobian_lower=best, boxes=boxes, converged=converged)


# -- the sampled lower bound (independent of the interval form) --------------------------------------

def _region_arrays(region: Region) -> tuple[FloatArray, FloatArray]:
    """Low and high ends of the flat box ``[qd, dqd, ddqd, e, r]``."""
    pairs = [iv for part in region.box() for iv in part]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


T_MIN = 1e-4  # smallest scale of z in the sampled search: float X is still accurate to ~1e-10 there


def _ratio_at(model: KernelModel, mu: FloatArray, n: int, lo: FloatArray, hi: FloatArray, u: FloatArray) -> tuple[float, FloatArray]:
    """``||X|| / ||z||`` (auxiliary_term) at the point ``u`` of ``[0, 1]^(5n) x [T_MIN, 1]``, and the state."""
    v = lo + u[:-1] * (hi - lo)
    v[3 * n :] *= u[-1]  # z = t u_z stays in the error box: it is convex and contains 0
    qd, dqd, ddqd, e, r = (v[k * n : (k + 1) * n] for k in range(5))
    z = float(np.sqrt(e @ e + r @ r))
    if z == 0.0:
        return 0.0, v
    de = r - mu * e
    x = auxiliary_term(model, qd - e, dqd - de, qd, dqd, ddqd, mu)
    return float(np.linalg.norm(x)) / z, v


def sampled_lower(
    model: KernelModel, mu: FloatArray, region: Region, rng: np.random.Generator, *, samples: int, starts: int,
) -> tuple[float, dict[str, list[float]]]:
    """The largest ``||X|| / ||z||`` found: ``samples`` random points, then L-BFGS-B from the best
    ``starts`` of them (values at points of the region, so a lower bound of the supremum)."""
    from scipy.optimize import minimize

    n = region.n_joints
    lo, hi = _region_arrays(region)
    dim = lo.size + 1
    u = rng.uniform(0.0, 1.0, (samples, dim))
    u[:, -1] = np.where(rng.uniform(size=samples) < 0.5, 1.0, np.exp(rng.uniform(np.log(T_MIN), 0.0, samples)))
    values = np.array([_ratio_at(model, mu, n, lo, hi, row)[0] for row in u])
    bounds = [(0.0, 1.0)] * (dim - 1) + [(T_MIN, 1.0)]
    best_value, best_u = float(values.max()), u[int(np.argmax(values))]
    for k in np.argsort(values)[::-1][:starts]:
        res = minimize(lambda x: -_ratio_at(model, mu, n, lo, hi, x)[0], u[k], method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": 60})
        value = _ratio_at(model, mu, n, lo, hi, np.clip(res.x, [b[0] for b in bounds], [b[1] for b in bounds]))[0]
        if value > best_value:
            best_value, best_u = value, np.clip(res.x, [b[0] for b in bounds], [b[1] for b in bounds])
    _, v = _ratio_at(model, mu, n, lo, hi, best_u)
    at = {k: v[i * n : (i + 1) * n].tolist() for i, k in enumerate(("qd", "dqd", "ddqd", "e", "r"))}
    return best_value, at


def residual_at_zero_error(model: KernelModel, mu: FloatArray, region: Region, rng: np.random.Generator, points: int) -> float:
    """The largest ``||X(w, 0)||`` (``auxiliary_term`` on the trajectory itself) at ``points`` seeded desired
    states of the region: 0 up to rounding when the regressor covers the plant."""
    lo, hi = _region_arrays(region)
    n = region.n_joints
    worst = 0.0
    for _ in range(points):
        v = rng.uniform(lo, hi)
        qd, dqd, ddqd = v[:n], v[n : 2 * n], v[2 * n : 3 * n]
        worst = max(worst, float(np.linalg.norm(auxiliary_term(model, qd, dqd, qd, dqd, ddqd, mu))))
    return worst


def check_against_reference(form: Form, region: Region, rng: np.random.Generator, points: int) -> float:
    """The largest ``|X_balls - auxiliary_term|`` at ``points`` seeded points of the region (point balls);
    a :class:`CertificationError` above :data:`POINT_TOLERANCE`, or where a ball misses the reference by more."""
    lo, hi = _region_arrays(region)
    n = region.n_joints
    worst = 0.0
    for _ in range(points):
        v = rng.uniform(lo, hi)
        qd, dqd, ddqd, e, r = (v[k * n : (k + 1) * n] for k in range(5))
        ref = auxiliary_term(form.model, qd - e, dqd - (r - np.asarray(form.mu) * e), qd, dqd, ddqd, np.asarray(form.mu))
        balls = form.x_balls([arb(float(x)) for x in v])
        for b, want in zip(balls, ref, strict=True):
            miss = abs(float(b.mid()) - float(want)) + float(b.rad())
            worst = max(worst, miss)
    if not worst <= POINT_TOLERANCE:
        raise CertificationError(f"the interval form of X disagrees with auxiliary_term by {worst:.3g} N m at a sampled point "
                                 f"(tolerance {POINT_TOLERANCE:g}): no certificate")
    return worst


def _positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ParameterError(name, f"must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _method(form: Form, samples: int, starts: int, seed: int) -> str:
    """How a certified figure was obtained (the certificate's method string)."""
    sampled = f"sampled lower bound from {samples} points and {starts} L-BFGS-B maximisations (seed {seed})"
    if isinstance(form, TreeForm):
        return ("branch and bound over the region's box: X of the tree arm by a polarised Newton-Euler pass (C the "
                "Christoffel form), J = dX/dz by forward differentiation in arb ball arithmetic (python-flint), enclosed "
                "per box by the intersection of the direct ball evaluation and the mean value form (second derivatives "
                "by nested forward differentiation), split along the largest smear, ||J||_2 <= ||mid||_2 + ||rad||_F; "
                "X(w, 0) = 0 proved in exact rational polynomials modulo cos^2 + sin^2 = 1 (the recursive dynamics "
                "equals the base-frame regressor times phi for this geometry); that this X is the X of the model's "
                "compiled kernels is checked at seeded points, not proved; " + sampled)
    return ("branch and bound over the region's box: J = dX/dz by forward differentiation in arb ball arithmetic "
            "(python-flint), ||J||_2 <= ||mid||_2 + ||rad||_F; X(w, 0) = 0 proved in exact rationals; " + sampled)


def ratio_bound(
    model: KernelModel, mu: Any, region: Region, *, rel_tol: float = 0.05, max_boxes: int = 20000, max_dims: int = MAX_DIMS,
    seed: int = 0, samples: int = 4000, starts: int = 24, check_points: int = 64, form: Form | None = None,
) -> RatioBound:
    """Certified upper and sampled lower bounds of ``sup ||X|| / ||z||`` over ``region`` (module docstring).

    Parameters
    ----------
    model : KernelModel
        The true arm (the plant: X uses the true M, C, G, F and phi).
    mu : scalar, vector or diagonal matrix
        The controller's error-filter gain (> 0).
    region : Region
        The states (:mod:`adaptarm.certify.region`); its joints must match the model's.
    rel_tol : float
        Branch and bound stops when its bound is within ``rel_tol`` of the largest ``||J||_2`` at a box
        midpoint (> 0).
    max_boxes : int
        At most this many ball evaluations of J (>= 1); the bound stays rigorous if it is reached.
    max_dims : int
        Regions of more coordinates than this (5 per joint) get a sampled bound only (>= 1; default 15:
        three joints).
    seed : int
        Seed of the NumPy Generator for the sampled bound and the agreement check.
    samples, starts : int
        Random points, and local maximisations from the best of them, for the sampled bound.
    check_points : int
        Points at which the interval form is compared with ``auxiliary_term`` (>= 1).
    form : optional
        The interval form to use (default: the model's, :func:`interval_form`); for tests.

    Raises
    ------
    ParameterError
        Bad arguments, or a region with another number of joints than the model.
    CertificationError
        The interval form disagrees with ``auxiliary_term``, X does not vanish at zero error, or a sampled
        value exceeds the certified bound.
    """
    started = time.perf_counter()
    mu = as_diagonal("mu", mu, model.n_joints)
    if not isinstance(region, Region):
        raise ParameterError("region", f"expected a Region, got {type(region).__name__}")
    if region.n_joints != model.n_joints:
        raise ParameterError("region", f"has {region.n_joints} joints, the model {model.n_joints}")
    if isinstance(rel_tol, bool) or not isinstance(rel_tol, (int, float)) or not (0.0 < rel_tol and math.isfinite(rel_tol)):
        raise ParameterError("rel_tol", f"must be a finite number > 0, got {rel_tol!r}")
    max_boxes = _positive_int("max_boxes", max_boxes)
    max_dims = _positive_int("max_dims", max_dims)
    samples = _positive_int("samples", samples)
    starts = _positive_int("starts", starts, 0)
    check_points = _positive_int("check_points", check_points)
    rng = np.random.default_rng(seed)
    dims = 5 * model.n_joints
    form = form if form is not None else interval_form(model, mu)
    reason = ""
    if form is None:
        reason = no_form_reason(model)
    elif dims > max_dims:
        reason = f"{dims} coordinates exceed max_dims = {max_dims}: bisection is intractable"
    if reason:
        lower, at = sampled_lower(model, mu, region, rng, samples=samples, starts=starts)
        residual = residual_at_zero_error(model, mu, region, rng, points=check_points)
        if residual > POINT_TOLERANCE:
            reason += (f"; X(w, 0) is not 0 at sampled desired states (largest ||X|| = {residual:.3g} N m at z = 0): the "
                       "regressor does not cover the plant, so ||X|| / ||z|| is unbounded near z = 0 and no rho bounds it")
        return RatioBound(status=SAMPLED, upper=None, lower=lower, gap=None, lower_at=at, jacobian_lower=None, boxes=0,
                          converged=False, rel_tol=float(rel_tol), method=f"sampled: {samples} points, {starts} L-BFGS-B "
                          f"maximisations (seed {seed})", reason=reason + "; the figure is sampled, not certified",
                          wall_s=time.perf_counter() - started, region=region)
    check_against_reference(form, region, rng, check_points)
    if not form.vanishes_at_zero_error():
        raise CertificationError("X(w, 0) is not identically 0 (the regressor identity fails in exact arithmetic): "
                                 "||X|| / ||z|| is unbounded near z = 0, so no rho bounds it")
    lo, hi = _region_arrays(region)
    lower, at = sampled_lower(model, mu, region, rng, samples=samples, starts=starts)
    search = _branch_and_bound(form, lo, hi, float(rel_tol), max_boxes, floor=lower)
    if lower > search.upper:
        raise CertificationError(f"a sampled ||X|| / ||z|| = {lower:.6g} exceeds the 'certified' bound {search.upper:.6g}: "
                                 "the interval form is wrong; no certificate")
    reason = "" if search.converged else (f"max_boxes = {max_boxes} reached before the bound came within rel_tol = {rel_tol:g} "
                                          "of its own lower figure: the bound is rigorous but the gap is wider")
    return RatioBound(
        status=CERTIFIED, upper=search.upper, lower=lower, gap=(search.upper - lower) / lower if lower > 0 else None,
        lower_at=at, jacobian_lower=search.jacobian_lower, boxes=search.boxes, converged=search.converged,
        rel_tol=float(rel_tol),
        method=_method(form, samples, starts, seed),
        reason=reason, wall_s=time.perf_counter() - started, region=region,
    )


def ratio_bound_for_scenario(
    scenario: Any, controller: str, *, settings: Any = None, region: Region | dict[str, Any] | None = None,
    horizon: float | None = None, **kwargs: Any,
) -> RatioBound:
    """:func:`ratio_bound` for a scenario's plant and controller's mu, over ``region`` (a Region, or
    overrides of :func:`~adaptarm.certify.region.region_from_scenario`'s default)."""
    from ..scenarios.registry import get_scenario
    from .region import region_from_scenario

    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    if settings is None or isinstance(settings, dict):
        settings = scenario.settings(dict(settings or {}))
    if not isinstance(region, Region):
        region = region_from_scenario(scenario, controller, settings=settings, overrides=region, horizon=horizon)
    setup = scenario.build(settings, controller)
    return ratio_bound(setup.model, setup.controller.mu, region, **kwargs)
