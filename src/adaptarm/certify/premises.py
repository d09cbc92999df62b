"""The stability argument's premises other than the bound itself, each a named :class:`Premise`.

Each premise is decided over a :class:`~adaptarm.certify.region.Region` and gets one of five statuses:

- ``"certified"``: proved, by exact rational arithmetic on the gains' float values, or by ``arb`` ball
  arithmetic with subdivision over the region;
- ``"fails"``: shown false, exactly, or at a point of the region (a value computed in floats);
- ``"undecided"``: a rigorous bound is on the wrong side of the threshold and a sampled one on the
  right side: the subdivision was too coarse to decide;
- ``"sampled, not certified"``: it holds at every sampled point and nothing proves it (arms without
  an interval form);
- ``"not applicable"``: the premise does not arise (the discrete-time margin in continuous mode).

Derivations (chapter 3 of the thesis, redone; where they differ from the print, it says so)
-------------------------------------------------------------------------------------------
**The decrease of V, (3.42)-(3.44).**  With the law (3.31) and ``Lambda tau = (I + delta_hat + delta_tilde)
tau`` the closed loop is (3.36), ``M dr/dt = -Vm r + X + Yd phi_tilde - Kr r - kn rho^2 r - e -
delta_tilde tau``.  For V1 (3.38) (BAC) and V2 (3.45) with the weights ``1/(2 gamma)`` (PAC; the thesis
prints ``1/gamma`` but differentiates as if the half were there), the skew symmetry of ``dM/dt - 2 Vm``,
the parameter update (3.32) and the effectiveness update (with the signs the proof needs, not the
printed ones: :mod:`adaptarm.laws.controllers`, ``update_sign``) leave::

    dV/dt <= r^T X - r^T Kr r - kn rho^2 ||r||^2 - e^T mu e
          <= S ||z|| ||r|| - lmin(Kr) ||r||^2 - kn rho^2 ||r||^2 - lmin(mu) ||e||^2,

where ``S`` bounds ``||X|| / ||z||`` over the region (:mod:`adaptarm.certify.bound`).  Young's
inequality ``S ||z|| ||r|| <= eps S^2 ||r||^2 + ||z||^2 / (4 eps)`` with ``eps = kn rho0^2 / S^2``
(``rho0`` the smallest value of rho, at e = 0) gives ``dV/dt <= -kappa ||z||^2`` with::

    kappa = min(lmin(Kr), lmin(mu)) - S^2 / (4 kn rho0^2) > 0.          (decrease condition)

With ``S <= rho0`` (premise (3.29)) this is implied by the printed (3.37), ``min(lmin(Kr), lmin(mu)) >
1/(4 kn)``: the thesis takes ``eps = kn``, which needs (3.29) and (3.37) together.  The derivation of
(3.37) from (3.43) is as printed (Young with ``eps = kn``); where this module differs is in what
(3.37) is worth alone: it is a condition on the gains only and proves nothing unless (3.29) holds on
the region with the same rho, which is why the certificate states both and, beside them, the
decrease condition (informative: it holds exactly when (3.29) and (3.37) hold for ``rho' = S`` and
``kn' = kn rho0^2 / S^2``, which give the same ``kn rho^2`` term when rho is constant).

**Effectiveness.**  BAC: V1's log terms are finite and V1 is minimal at ``delta_hat = delta`` only when
``delta_min < delta < delta_max`` (then ``sigma = (delta - delta_max) / Delta`` lies in (-1, 0); at
``delta = delta_min`` the minimum of V1 moves to the bound).  PAC: the projection inequality (3.35)
needs ``delta`` in the shrunk box ``[delta_min + epsilon, delta_max - epsilon]``.  Both need ``delta_min
> -1`` so that ``I + delta_hat`` is invertible, and SAC's proof (section 3.1) assumes ``Lambda = I``,
``delta = 0``.  The proofs take ``delta`` constant; a region with a range of ``delta`` (a step fault)
covers each constant value, and the argument restarts at the change.

**Positive definiteness of V.**  V's quadratic part has the block-diagonal matrix ``diag(M(q)/2, I/2,
Gamma^-1/2[, 1/(2 gamma)])``: it is positive definite over the region when ``lmin(M(q)) > 0`` for every
``q = qd - e`` of the region (Gamma and gamma are positive by construction of the controller).  For
the two-link arm ``lmin(M)`` is bounded below over the region's ``q2`` range by subdivision and ball
arithmetic (:func:`adaptarm.certify.balls.symmetric_min_eigen_lower`), and for tree (URDF) arms over the
q box the same way, M's balls by Newton-Euler (:mod:`adaptarm.certify.tree`); for other arms (the QArm's
own kernels) it is sampled.

**Discrete-time margin (a sufficient condition of this module's own derivation).**  At the controller's
rate ``1/T`` the torque is held over each sample.  Keep only the fastest part of (3.36), the damping
of r, freeze M over a sample, and write ``D = Lambda (I + delta_hat)^-1`` (diagonal, entries ``(1 +
delta_i) / (1 + delta_hat_i)``) and ``K = Kr + kn rho^2 I``: ``M dr/dt = -D K r(t_k)`` on ``[t_k, t_k +
T)``, so ``r(t_k + T) = (I - T M^-1 D K) r(t_k)``.  ``M^-1 D K`` is similar to ``P M^-1 P`` with ``P =
(D K)^(1/2)``: its eigenvalues are real, in ``(0, max_i(D_i K_i) / lmin(M)]``; the iteration contracts
when they are below ``2 / T``.  So::

    T max_i(D_i K_i) / lmin(M) < 2                                     (discrete-time margin)

over the region (``rho`` its largest value there, ``D_i`` at ``delta_i`` high and ``delta_hat_i`` low) is
sufficient for this simplified loop.  It is not a proof of the sampled-data stability of the full
loop (it leaves out Coriolis and friction terms, the variation of M and of the estimates within a
sample, and the coupling through e); it is the limit the arm7 work met (``kn rho^2`` against the
rate and M's smallest eigenvalue), stated so that it can be checked.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import asdict, dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from flint import arb

from .._validation import FloatArray
from ..models.base import KernelModel
from . import tree, two_link
from .balls import ARB, Dual, ball, symmetric_min_eigen_lower, upper, variables
from .bound import RatioBound
from .region import Region

CERTIFIED = "certified"
FAILS = "fails"
UNDECIDED = "undecided"
SAMPLED = "sampled, not certified"
NOT_APPLICABLE = "not applicable"
STATUSES = (CERTIFIED, FAILS, UNDECIDED, SAMPLED, NOT_APPLICABLE)
MAX_TREE_JOINTS = 4  # tree arms with more joints get a sampled lmin(M): their q box is too wide to bisect
POINT_RTOL = 1e-9  # a float value at a point counts as a counterexample only beyond this relative margin


@dataclass(frozen=True)
class Premise:
    """One premise of the stability argument, decided over a region.

    Attributes
    ----------
    name : str
        Short identifier (``ratio_3_29``, ``gain_3_37``, ``decrease``, ``effectiveness``,
        ``lyapunov_pd``, ``discrete_margin``).
    statement : str
        What must hold, in words and symbols.
    status : str
        One of :data:`STATUSES` (module docstring).
    value, threshold : float or None
        The bounded quantity (its rigorous bound where certified) and what it is compared with.
    margin : float or None
        How far inside the premise is (> 0, or >= 0 for a closed condition, means it holds).
    method, detail : str
        How it was decided, and the figures behind it.
    required : bool
        Whether the certificate's verdict needs it (the decrease condition is informative).
    """

    name: str
    statement: str
    status: str
    value: float | None
    threshold: float | None
    margin: float | None
    method: str
    detail: str = ""
    required: bool = True

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"unknown premise status {self.status!r}")

    @property
    def holds(self) -> bool:
        """Proved to hold (or not arising)."""
        return self.status in (CERTIFIED, NOT_APPLICABLE)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Premise:
        return cls(**{k: data[k] for k in ("name", "statement", "status", "value", "threshold", "margin", "method", "detail",
                                          "required")})


def _frac(x: float) -> Fraction:
    return Fraction(float(x))


def _f(x: Fraction | float | None) -> float | None:
    return None if x is None else float(x)


# -- (3.29), (3.37) and the decrease condition -------------------------------------------------------

def max_error_norm(region: Region) -> float:
    """The largest ``||e||`` over the region's error box (rounded up)."""
    return upper(sum((arb(max(lo * lo, hi * hi)) for lo, hi in region.e), arb(0)).sqrt())


def ratio_premise(ratio: RatioBound, rho0: float, rho1: float) -> Premise:
    """(3.29): ``||X|| <= rho(||e||) ||z||`` on the region, with ``rho = rho0 + rho1 ||e||``.

    Since ``rho >= rho0``, ``rho0 >= S`` (the certified bound) proves it; a point of the region where
    ``||X|| / ||z||`` exceeds ``rho(||e||)`` there disproves it."""
    at_e = float(np.linalg.norm(ratio.lower_at["e"]))
    rho_at = rho0 + rho1 * at_e
    statement = "||X|| <= rho(||e||) ||z|| over the region (X of (3.28), z = [e; r])"
    detail = (f"rho0 = {rho0:.6g}" + (f", rho1 = {rho1:.6g}" if rho1 else "") + f"; sampled sup ||X||/||z|| >= {ratio.lower:.6g}"
              + (f", certified <= {ratio.upper:.6g}" if ratio.upper is not None else ""))
    if ratio.lower > rho_at * (1.0 + POINT_RTOL):
        return Premise("ratio_3_29", statement, FAILS, ratio.lower, rho_at, rho_at - ratio.lower,
                       f"a point of the region (||X|| from auxiliary_term, floats): {ratio.method}",
                       detail + f"; at that point rho(||e||) = {rho_at:.6g}" + ("" if ratio.certified else f"; {ratio.reason}"))
    if not ratio.certified or ratio.upper is None:
        return Premise("ratio_3_29", statement, SAMPLED, ratio.lower, rho0, rho0 - ratio.lower, ratio.method,
                       detail + f"; {ratio.reason}")
    if rho0 >= ratio.upper:
        return Premise("ratio_3_29", statement, CERTIFIED, ratio.upper, rho0, rho0 - ratio.upper, ratio.method, detail)
    return Premise("ratio_3_29", statement, UNDECIDED, ratio.upper, rho0, rho0 - ratio.upper, ratio.method,
                   detail + "; rho0 lies between the sampled and the certified figure: a tighter bound (smaller rel_tol, "
                            "more boxes, a smaller region) may decide it")


def _gain_floor(kr: FloatArray, mu: FloatArray) -> Fraction:
    return min(min(_frac(x) for x in kr), min(_frac(x) for x in mu))


def gain_condition(kr: FloatArray, mu: FloatArray, kn: float) -> Premise:
    """(3.37): ``min(lmin(Kr), lmin(mu)) > 1 / (4 kn)``, decided exactly (the gains' floats as rationals)."""
    floor = _gain_floor(kr, mu)
    statement = "min(lmin(Kr), lmin(mu)) > 1/(4 kn)   (3.37)"
    method = "exact rational arithmetic on the gains' float values"
    if kn <= 0.0:
        return Premise("gain_3_37", statement, FAILS, float(floor), math.inf, -math.inf, method,
                       "kn = 0: 1/(4 kn) is infinite (no damping term)")
    need = 1 / (4 * _frac(kn))
    margin = floor - need
    return Premise("gain_3_37", statement, CERTIFIED if margin > 0 else FAILS, float(floor), float(need), float(margin), method,
                   f"min(lmin(Kr), lmin(mu)) = {float(floor):.6g}, 1/(4 kn) = {float(need):.6g}; proves nothing without "
                   "(3.29) for the same rho")


def decrease_condition(kr: FloatArray, mu: FloatArray, kn: float, rho0: float, ratio: RatioBound) -> Premise:
    """``min(lmin(Kr), lmin(mu)) > S^2 / (4 kn rho0^2)`` with S the bound of ``||X|| / ||z||`` (module
    docstring): informative (``required=False``); the thesis's premises (3.29) and (3.37) imply it."""
    floor = _gain_floor(kr, mu)
    statement = "min(lmin(Kr), lmin(mu)) > S^2 / (4 kn rho0^2), S >= sup ||X||/||z||   (dV/dt <= -kappa ||z||^2)"
    certified = ratio.certified and ratio.upper is not None
    s = float(ratio.upper) if certified else float(ratio.lower)  # type: ignore[arg-type]
    method = ("S certified (ball arithmetic), the rest in exact rationals" if certified
              else "S sampled (a lower figure of the supremum): not certified")
    if kn <= 0.0 or rho0 <= 0.0:
        return Premise("decrease", statement, FAILS, float(floor), math.inf, -math.inf, method,
                       "kn rho0^2 = 0: no damping term to dominate X", required=False)
    need = _frac(s) ** 2 / (4 * _frac(kn) * _frac(rho0) ** 2)
    margin = floor - need
    if not certified:
        status = FAILS if margin <= 0 else SAMPLED  # with the sampled S, failing here fails for the true S too
    else:
        sampled_need = _frac(ratio.lower) ** 2 / (4 * _frac(kn) * _frac(rho0) ** 2)
        status = CERTIFIED if margin > 0 else (FAILS if floor <= sampled_need else UNDECIDED)
    return Premise("decrease", statement, status, float(floor), float(need), float(margin), method,
                   f"S = {s:.6g}; kn rho0^2 = {kn * rho0 * rho0:.6g}; the same kn rho^2 with rho' = S gives kn' = "
                   f"{kn * rho0 * rho0 / (s * s):.6g}; informative: implied by (3.29) and (3.37)", required=False)


# -- effectiveness --------------------------------------------------------------------------------------

def effectiveness_premise(controller: Any, region: Region) -> Premise:
    """The effectiveness inside the interval the law's proof needs (module docstring), exactly."""
    name = getattr(controller, "name", "")
    method = "exact rational arithmetic on the bounds' float values"
    delta = region.delta
    if delta is None:
        return Premise("effectiveness", "true delta stated in the region", FAILS, None, None, None, method,
                       "the region has no delta interval: give region.delta")
    if name == "sac":
        worst = max(max(abs(_frac(lo)), abs(_frac(hi))) for lo, hi in delta)
        return Premise("effectiveness", "Lambda = I (delta = 0): SAC's proof (section 3.1) has no effectiveness",
                       CERTIFIED if worst == 0 else FAILS, float(worst), 0.0, float(-worst), method,
                       f"max |delta| over the region = {float(worst):.6g}")
    lower = [_frac(x) for x in controller.lower]
    upper_ = [_frac(x) for x in controller.upper]
    invertible = min(lo + 1 for lo in lower)
    if name == "pac":
        eps = _frac(controller.eps)
        statement = "delta_min + epsilon <= delta <= delta_max - epsilon (3.35), delta_min > -1"
        margins = [min(_frac(lo) - (dmin + eps), (dmax - eps) - _frac(hi))
                   for (lo, hi), dmin, dmax in zip(delta, lower, upper_, strict=True)]
        margin = min(min(margins), invertible)
        ok = min(margins) >= 0 and invertible > 0
        detail = f"epsilon = {float(eps):g}; shrunk box per joint " + ", ".join(
            f"[{float(a + eps):.6g}, {float(b - eps):.6g}]" for a, b in zip(lower, upper_, strict=True))
    else:
        statement = "delta_min < delta < delta_max (V1's log terms, sigma in (-1, 0)), delta_min > -1"
        margins = [min(_frac(lo) - dmin, dmax - _frac(hi)) for (lo, hi), dmin, dmax in zip(delta, lower, upper_, strict=True)]
        margin = min(min(margins), invertible)
        ok = min(margins) > 0 and invertible > 0
        detail = "open interval per joint " + ", ".join(f"({float(a):.6g}, {float(b):.6g})" for a, b in zip(lower, upper_, strict=True))
    detail += "; delta over the region " + ", ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in delta)
    if any(hi > lo for lo, hi in delta):
        detail += "; delta varies (a step fault): the proofs take it constant, the argument restarts at the change"
    return Premise("effectiveness", statement, CERTIFIED if ok else FAILS, float(min(margins)), 0.0, float(margin), method, detail)


# -- positive definiteness of M over the region ---------------------------------------------------------

def q_box(region: Region) -> list[tuple[float, float]]:
    """The joint angles of the region, ``q = qd - e``, as one interval per joint (rounded outwards)."""
    out = []
    for (a, b), (elo, ehi) in zip(region.qd, region.e, strict=True):
        out.append((math.nextafter(a - ehi, -math.inf), math.nextafter(b - elo, math.inf)))
    return out


@dataclass(frozen=True)
class InertiaBound:
    """``lmin(M(q))`` over the region's q box: a rigorous lower bound (None where there is no interval
    form) and the smallest sampled value (a value at a point: >= the infimum)."""

    lower: float | None
    sampled: float
    boxes: int
    method: str


def _two_link_lmin(th: list[float], lo: float, hi: float) -> float:
    (m11, m12), (_, m22) = two_link.inertia([arb(x) for x in th], ball(lo, hi).cos())
    return symmetric_min_eigen_lower([[m11, m12], [m12, m22]])


def _tree_inertia(arm: tree.TreeArm, q: list[Any]) -> list[list[Any]]:
    """``M(q)`` in the arithmetic of ``q``'s entries: column j is the Newton-Euler pass of
    :func:`adaptarm.certify.tree.rnea` with zero velocities, no gravity and the unit acceleration of joint j,
    plus the rotor inertias on the diagonal (``arm``'s constants in balls)."""
    n = arm.n
    rots = tree.rotations(ARB, arm, q)
    zero = [0] * n
    cols = [tree.rnea(arm, rots, zero, zero, [1 if j == i else 0 for j in range(n)], gravity=False) for i in range(n)]
    return [[cols[j][i] + (arm.ia[i] if i == j else 0) for j in range(n)] for i in range(n)]


def _tree_inertia_balls(arm: tree.TreeArm, lo: FloatArray, hi: FloatArray) -> list[list[arb]]:
    """Balls containing ``M(q)`` at every ``q`` of the box ``[lo, hi]``: per entry the narrower of the direct
    ball evaluation and the mean value form ``M(m) + sum_k dM/dq_k(box) (q_k - m_k)`` (``m`` the midpoint,
    the slopes by forward differentiation over the box), whose excess width is second order in the box's."""
    n = lo.size
    boxes = [ball(a, b) for a, b in zip(lo, hi, strict=True)]
    mid = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
    offsets = [box - arb(m) for box, m in zip(boxes, mid, strict=True)]  # q - m over the box, rounded outwards
    direct = _tree_inertia(arm, boxes)
    at_mid = _tree_inertia(arm, [arb(m) for m in mid])
    slopes = _tree_inertia(arm, variables(boxes, arb(0), arb(1)))
    out = []
    for i in range(n):
        row = []
        for j in range(n):
            d = arb(0) + direct[i][j]
            g = slopes[i][j].g if isinstance(slopes[i][j], Dual) else ()
            mv = arb(0) + at_mid[i][j]
            for k, gk in enumerate(g):
                mv += gk * offsets[k]
            row.append(mv if mv.rad() < d.rad() else d)  # both contain M_ij over the box: keep the narrower
        out.append(row)
    return out


def _lowest_bound(bound: Any, split: Any, lo: FloatArray, hi: FloatArray, target: float,
                  max_boxes: int) -> tuple[float, int, int]:
    """Branch and bound of a minimum over the box ``[lo, hi]``: the piece with the lowest ``bound(a, b)``
    (a rigorous lower bound over the piece) is bisected along coordinate ``split(a, b)`` until the lowest
    bound reaches ``target`` or ``max_boxes`` pieces were bounded.  Returns the lowest bound (rigorous
    either way), the pieces bounded and the pieces left."""
    counter = itertools.count()
    heap = [(bound(lo, hi), next(counter), lo, hi)]
    boxes = 1
    while heap[0][0] < target and boxes + 2 <= max_boxes:
        _, _, a, b = heapq.heappop(heap)
        k = split(a, b)
        cut = 0.5 * (a[k] + b[k])
        for x, y in ((a[k], cut), (cut, b[k])):
            ca, cb = a.copy(), b.copy()
            ca[k], cb[k] = x, y
            heapq.heappush(heap, (bound(ca, cb), next(counter), ca, cb))
        boxes += 2
    return heap[0][0], boxes, len(heap)


def _tree_inertia_bound(model: KernelModel, lo: FloatArray, hi: FloatArray, target: float,
                        max_boxes: int) -> tuple[float, int, int]:
    """:func:`_lowest_bound` of ``lmin(M(q))`` over the q box, each piece split along the coordinate whose
    halves' float M differ most (only the choice of split depends on floats)."""
    arm = tree.tree_arm(model).constants(ARB)

    def bound(a: FloatArray, b: FloatArray) -> float:
        return symmetric_min_eigen_lower(_tree_inertia_balls(arm, a, b))

    def split(a: FloatArray, b: FloatArray) -> int:
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        moves = []
        for k in range(a.size):
            up, down = mid.copy(), mid.copy()
            up[k] += half[k]
            down[k] -= half[k]
            moves.append(float(np.linalg.norm(model.inertia(up) - model.inertia(down))) if half[k] > 0 else -1.0)
        return int(np.argmax(moves)) if max(moves) > 0.0 else int(np.argmax(b - a))

    return _lowest_bound(bound, split, lo, hi, target, max_boxes)


def inertia_bound(model: KernelModel, region: Region, *, seed: int = 0, samples: int = 2000, rel_tol: float = 1e-3,
                  max_boxes: int = 4000) -> InertiaBound:
    """``lmin(M(q))`` over the region (module docstring): certified for the two-link arm (M depends on q2
    only; its interval is bisected until the bound is within ``rel_tol`` of the sampled minimum) and for
    tree (URDF) arms (M in ball arithmetic by Newton-Euler, the q box bisected the same way, at most
    ``max_boxes`` pieces: the bound stays rigorous, with a wider gap, when that is reached); sampled from
    ``model.inertia`` at seeded points and the box's corners otherwise."""
    box = q_box(region)
    rng = np.random.default_rng(seed)
    lo, hi = np.array([b[0] for b in box]), np.array([b[1] for b in box])
    points = list(rng.uniform(lo, hi, (samples, lo.size)))
    points += [np.array(c) for c in itertools.product(*box)] if lo.size <= 10 else []
    sampled = min(float(np.linalg.eigvalsh(model.inertia(q))[0]) for q in points)
    target = sampled - rel_tol * abs(sampled)
    if tree.applies_to(model) and model.n_joints > MAX_TREE_JOINTS:
        return InertiaBound(None, sampled, 0, f"sampled: lmin(model.inertia(q)) at {len(points)} points of the q box "
                                              f"(seed {seed}); {model.n_joints} joints: bisecting a q box of more than "
                                              f"{MAX_TREE_JOINTS} is intractable (arm7: no proof in 400 pieces): not certified")
    if tree.applies_to(model):
        certified, boxes, pieces = _tree_inertia_bound(model, lo, hi, target, max_boxes)
        if certified > -math.inf:
            reached = "" if certified >= target else f"; max_boxes = {max_boxes} reached"
            return InertiaBound(certified, sampled, boxes, f"arb ball arithmetic on M(q) by Newton-Euler over the q box, "
                                                           f"bisected into {pieces} pieces (Weyl + a Cholesky proof per piece)"
                                                           f"{reached}; sampled at {len(points)} points (seed {seed})")
        return InertiaBound(None, sampled, boxes, f"sampled: lmin(model.inertia(q)) at {len(points)} points of the q box "
                                                  f"(seed {seed}); the ball enclosure of M proved nothing in {boxes} pieces: "
                                                  "not certified")
    if not two_link.applies_to(model):
        return InertiaBound(None, sampled, 0, f"sampled: lmin(model.inertia(q)) at {len(points)} points of the q box "
                                              f"(seed {seed}); no interval form of M for {model.name!r}: not certified")
    th = [float(x) for x in model.theta]
    a, b = box[1]
    for q2 in np.linspace(a, b, 65):  # the sampled figure along q2 alone (M does not depend on q1)
        sampled = min(sampled, float(np.linalg.eigvalsh(model.inertia(np.array([box[0][0], q2])))[0]))
    target = sampled - rel_tol * abs(sampled)
    certified, boxes, pieces = _lowest_bound(lambda lo2, hi2: _two_link_lmin(th, float(lo2[0]), float(hi2[0])),
                                             lambda lo2, hi2: 0, np.array([a]), np.array([b]), target, max_boxes)
    return InertiaBound(certified, sampled, boxes, f"arb ball arithmetic on M(q2) over q2 in [{a:.6g}, {b:.6g}] bisected "
                                                   f"into {pieces} pieces (Weyl + a Cholesky proof per piece)")


def lyapunov_premise(controller: Any, bound: InertiaBound) -> Premise:
    """V's quadratic part positive definite over the region: ``lmin(M(q)) > 0`` (module docstring)."""
    statement = "V's matrix diag(M(q)/2, I/2, Gamma^-1/2[, 1/(2 gamma)]) positive definite: lmin(M(q)) > 0 over the region"
    gains = [float(x) for x in getattr(controller, "gamma_phi", [1.0])] + [float(x) for x in getattr(controller, "gamma_delta", [])]
    detail = f"lmin(M) sampled min {bound.sampled:.6g}" + (f", certified >= {bound.lower:.6g}" if bound.lower is not None else "")
    detail += f"; Gamma, gamma > 0: {min(gains) > 0}"
    if bound.sampled <= 0.0 or min(gains) <= 0.0:
        return Premise("lyapunov_pd", statement, FAILS, bound.sampled, 0.0, bound.sampled, bound.method, detail)
    if bound.lower is None:
        return Premise("lyapunov_pd", statement, SAMPLED, bound.sampled, 0.0, bound.sampled, bound.method, detail)
    status = CERTIFIED if bound.lower > 0.0 else UNDECIDED
    return Premise("lyapunov_pd", statement, status, bound.lower, 0.0, bound.lower, bound.method, detail)


# -- the discrete-time margin -------------------------------------------------------------------------

def discrete_margin_premise(controller: Any, region: Region, bound: InertiaBound, *, mode: str, rate_hz: float) -> Premise:
    """``T max_i(D_i K_i) / lmin(M) < 2`` over the region (module docstring: a sufficient condition of
    this module's own derivation, for a simplified loop)."""
    statement = "T max_i(D_i K_i) / lmin(M) < 2, K = Kr + kn rho^2, D = (1 + delta)/(1 + delta_hat) (own derivation)"
    method = ("sufficient condition for the frozen-M, sample-held damping loop of r (module docstring), not a proof of the "
              "full sampled-data loop; ")
    if mode != "sampled":
        return Premise("discrete_margin", statement, NOT_APPLICABLE, None, 2.0, None, method + "continuous mode: no sample period",
                       f"mode = {mode}")
    rho_max = float(controller.rho0) + float(controller.rho1) * max_error_norm(region)
    kn = float(controller.kn)
    delta = region.delta or tuple((0.0, 0.0) for _ in range(region.n_joints))
    d_hat = region.delta_hat or tuple((0.0, 0.0) for _ in range(region.n_joints))
    period = arb(1.0) / arb(float(rate_hz))
    dk = [(arb(1.0) + arb(delta_hi)) / (arb(1.0) + arb(dhat_lo)) * (arb(float(k)) + arb(kn) * arb(rho_max) * arb(rho_max))
          for (_, delta_hi), (dhat_lo, _), k in zip(delta, d_hat, controller.kr, strict=True)]
    worst = max(upper(x) for x in dk)
    detail = (f"T = 1/{rate_hz:g} s, rho max = {rho_max:.6g}, max D_i K_i = {worst:.6g}, lmin(M) sampled {bound.sampled:.6g}"
              + (f", certified >= {bound.lower:.6g}" if bound.lower is not None else ""))
    sampled_value = float(period.mid()) * worst / bound.sampled if bound.sampled > 0 else math.inf
    if sampled_value >= 2.0:  # the sampled lmin is >= the true minimum: the condition fails for it too
        return Premise("discrete_margin", statement, FAILS, sampled_value, 2.0, 2.0 - sampled_value, method + "lmin(M) at a point",
                       detail + "; the sufficient condition fails, which does not show the loop unstable")
    if bound.lower is None or bound.lower <= 0.0:
        return Premise("discrete_margin", statement, SAMPLED, sampled_value, 2.0, 2.0 - sampled_value,
                       method + "lmin(M) sampled: not certified", detail)
    value = upper(period * arb(worst) / arb(bound.lower))
    status = CERTIFIED if value < 2.0 else UNDECIDED
    return Premise("discrete_margin", statement, status, value, 2.0, 2.0 - value, method + "lmin(M) certified, rounded upwards",
                   detail)
