"""X of (3.28) for any kinematic-tree arm of :mod:`adaptarm.models.tree` (the URDF models), written once
for every kind of number in :mod:`adaptarm.certify.balls` (floats, NumPy arrays, ``arb`` balls,
derivatives of either, exact polynomials), independently of the model's compiled kernels.

The arm is read from its ``theta`` (layout: :mod:`adaptarm.models.tree`) into exact rationals
(:class:`TreeArm`): each float is an exact dyadic rational, and every product of two constants (the
fixed rotation times the Rodrigues matrices below) is formed exactly before it enters an arithmetic
(rounded by floats, enclosed by balls, exact in polynomials).  A constant that is exactly 0 is
skipped (exact in every arithmetic, and it keeps balls narrow and the code fast on planar arms).

Kinematics
----------
Frame ``i`` is its joint's frame turned by ``q_i`` about its unit axis ``u_i``, in its parent's frame
``R_i(q_i) = R0_i Rot(u_i, q_i)`` with (Rodrigues) ``Rot = cos q (I - u u^T) + sin q [u]x + u u^T``,
so ``R_i = P_i cos q_i + Q_i sin q_i + W_i`` with constant ``P = R0 (I - u u^T)``, ``Q = R0 [u]x``,
``W = R0 u u^T``.  Velocities and accelerations are in each body's frame, moments about its origin,
gravity an upward acceleration of the base (as the model's conventions say).

M a + C b with the project's C
------------------------------
The project's C is the Christoffel form (:func:`adaptarm.models.tree.tree_coriolis`):
``C_ij(q, v) = sum_k c_ijk v_k`` with ``c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) / 2``.
``c_ijk`` is symmetric in ``j, k``, so ``Gamma(v, w)_i = sum_jk c_ijk v_k w_j = (C(q, v) w)_i`` is a
*symmetric bilinear* form in ``(v, w)`` whose quadratic form ``Gamma(v, v) = C(q, v) v`` is the
velocity-product torque of the equations of motion, which Newton-Euler computes with ``ddq = 0``
and no gravity.  A symmetric bilinear form is fixed by its quadratic form (polarisation:
``Gamma(v, w) = (Gamma(v + w, v + w) - Gamma(v - w, v - w)) / 4``), so ``C(q, v) w`` is the
*polarised* Newton-Euler pass :func:`rnea`: in every product of two velocity-linear quantities
``x(v) y(v)`` (``w x (w x h)``, ``w x (I w)``, ``(R^T w_p) x (u dq)``) the factor pair is replaced by
``(x(v) y(w) + x(w) y(v)) / 2``; every other operation is linear, so the result is symmetric,
bilinear and equal to Newton-Euler at ``v = w``, hence to ``Gamma``.  With the acceleration ``a``
and gravity added in the same pass::

    rnea(q, v = dq, w = b, acc = a) = M_rigid(q) a + C(q, dq) b + G(q)

one pass for ``M a + C b + G`` with ``a != b``, and X (``de = r - mu e``, ``q = qd - e``, ``dq = dqd -
de``, ``a = ddqd + mu de``, ``b = dqd + mu e``)::

    X = rnea(q, dq, b, a) + Ia a + fv dq + fc tanh(dq / w) - Yd(qd, dqd, ddqd) phi        (3.28)

``Ia`` the rotor inertias on M's diagonal, ``fv``, ``fc`` and ``w`` the friction of the model (a
Coulomb term only where ``fc != 0``).

Yd phi
------
The regressor times the model's regressor parameters ``phi`` (:func:`regressor_times`), as
:func:`adaptarm.analysis.lyapunov.auxiliary_term` uses them: each body's wrench, linear in its ten
parameters (taken from ``phi``, not from the bodies of ``theta``), turned into the base frame and
projected on every ancestor's axis about that joint's origin (no recursion through the parents);
then ``fv dq + fc tanh(dq / w)`` from ``phi``'s friction entries and ``Ia ddq`` where the rotor
inertias are estimated.  It shares the forward kinematics (velocities and accelerations) with
:func:`rnea`, not the wrench recursion.

What the exact check proves
---------------------------
:meth:`adaptarm.certify.bound.TreeForm.vanishes_at_zero_error` evaluates this X at ``e = r = 0`` in
exact rational polynomials with ``cos qd_i``, ``sin qd_i``, ``dqd_i``, ``ddqd_i`` and ``tanh(dqd_i /
w)`` as free symbols and reduces the result modulo ``cos^2 + sin^2 = 1`` (:func:`reduce_unit_circle`);
a zero remainder proves ``X(w, 0) = 0`` for every desired state, i.e. that the recursive rigid-body
dynamics above equals the base-frame regressor times ``phi``, for this arm's exact (float) geometry.
That identity needs the geometry to be exactly orthonormal (unit axes, orthogonal fixed rotations):
:func:`unsupported` refuses arms whose floats are not, and arms with a sign (zero-width) Coulomb
friction, which has no derivative.  That the X proved and bounded here is the X of the project's kernels
is not proved: it is checked at seeded points to 1e-9 (``check_against_reference``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

from ..models.base import KernelModel

HEADER = 6  # n_joints, coulomb_width, gravity (3), armature_estimated (models.tree's layout)
Vec3 = tuple[Any, Any, Any]
Mat3 = tuple[Vec3, Vec3, Vec3]
ZERO3: Vec3 = (0, 0, 0)
MAX_PROOF_JOINTS = 4  # the exact polynomials of X(w, 0) grow with the chain's depth (7 joints: out of memory)


# -- arithmetic that skips exact zeros and ones (the int constants 0 and 1) ---------------------------

def _is(x: Any, value: int) -> bool:
    return type(x) is int and x == value


def mul(a: Any, b: Any) -> Any:
    """``a * b``; an int 0 factor gives int 0, an int 1 factor the other (exact in every arithmetic)."""
    if _is(a, 0) or _is(b, 0):
        return 0
    if _is(a, 1):
        return b
    if _is(b, 1):
        return a
    return a * b


def add(a: Any, b: Any) -> Any:
    if _is(a, 0):
        return b
    if _is(b, 0):
        return a
    return a + b


def sub(a: Any, b: Any) -> Any:
    if _is(b, 0):
        return a
    if _is(a, 0):
        return -b
    return a - b


def _sum(*xs: Any) -> Any:
    out: Any = 0
    for x in xs:
        out = add(out, x)
    return out


def dot(a: Sequence[Any], b: Sequence[Any]) -> Any:
    return _sum(mul(a[0], b[0]), mul(a[1], b[1]), mul(a[2], b[2]))


def cross(a: Sequence[Any], b: Sequence[Any]) -> Vec3:
    return (sub(mul(a[1], b[2]), mul(a[2], b[1])), sub(mul(a[2], b[0]), mul(a[0], b[2])),
            sub(mul(a[0], b[1]), mul(a[1], b[0])))


def vadd(*vs: Sequence[Any]) -> Vec3:
    return (_sum(*(v[0] for v in vs)), _sum(*(v[1] for v in vs)), _sum(*(v[2] for v in vs)))


def vsub(a: Sequence[Any], b: Sequence[Any]) -> Vec3:
    return sub(a[0], b[0]), sub(a[1], b[1]), sub(a[2], b[2])


def scale(k: Any, v: Sequence[Any]) -> Vec3:
    return mul(k, v[0]), mul(k, v[1]), mul(k, v[2])


def matvec(m: Sequence[Sequence[Any]], v: Sequence[Any]) -> Vec3:
    """``m v``."""
    return dot(m[0], v), dot(m[1], v), dot(m[2], v)


def matTvec(m: Sequence[Sequence[Any]], v: Sequence[Any]) -> Vec3:  # noqa: N802 - m^T, as written
    """``m^T v``."""
    return (_sum(mul(m[0][0], v[0]), mul(m[1][0], v[1]), mul(m[2][0], v[2])),
            _sum(mul(m[0][1], v[0]), mul(m[1][1], v[1]), mul(m[2][1], v[2])),
            _sum(mul(m[0][2], v[0]), mul(m[1][2], v[1]), mul(m[2][2], v[2])))


def matmul(a: Sequence[Sequence[Any]], b: Sequence[Sequence[Any]]) -> Mat3:
    cols = [(b[0][j], b[1][j], b[2][j]) for j in range(3)]
    return tuple(tuple(dot(a[i], cols[j]) for j in range(3)) for i in range(3))  # type: ignore[return-value]


# -- the arm in exact rationals -------------------------------------------------------------------------

@dataclass(frozen=True)
class TreeArm:
    """A tree model's constants as exact rationals (``Fraction``), or converted into one arithmetic by
    :meth:`constants` (exact 0 and 1 as the ints 0 and 1).

    ``rot_c``, ``rot_s``, ``rot_1``: ``P``, ``Q``, ``W`` of the module docstring per joint (3 x 3);
    ``bodies``: theta's ten parameters per body (m, h, Ixx, Ixy, Iyy, Ixz, Iyz, Izz); ``phi``: the
    regressor parameters ``Yd`` is multiplied by.
    """

    n: int
    parents: tuple[int, ...]
    axes: tuple[Vec3, ...]
    rot_c: tuple[Mat3, ...]
    rot_s: tuple[Mat3, ...]
    rot_1: tuple[Mat3, ...]
    origins: tuple[Vec3, ...]
    bodies: tuple[tuple[Any, ...], ...]
    fv: tuple[Any, ...]
    fc: tuple[Any, ...]
    ia: tuple[Any, ...]
    gravity: Vec3
    width: Fraction
    armature_estimated: bool
    phi: tuple[Any, ...]
    half: Any = Fraction(1, 2)

    def constants(self, ops: Any) -> TreeArm:
        """The same arm with every constant in the arithmetic of ``ops`` (``ops.rational``)."""
        def c(x: Any) -> Any:
            if isinstance(x, tuple):
                return tuple(c(y) for y in x)
            return 0 if x == 0 else (1 if x == 1 else ops.rational(x))

        return TreeArm(n=self.n, parents=self.parents, axes=c(self.axes), rot_c=c(self.rot_c), rot_s=c(self.rot_s),
                       rot_1=c(self.rot_1), origins=c(self.origins), bodies=c(self.bodies), fv=c(self.fv), fc=c(self.fc),
                       ia=c(self.ia), gravity=c(self.gravity), width=self.width,
                       armature_estimated=self.armature_estimated, phi=c(self.phi), half=c(self.half))


def _frac_matmul(a: Sequence[Sequence[Fraction]], b: Sequence[Sequence[Fraction]]) -> Mat3:
    return tuple(tuple(sum((a[i][k] * b[k][j] for k in range(3)), Fraction(0)) for j in range(3))  # type: ignore[return-value]
                 for i in range(3))


def tree_arm(model: KernelModel) -> TreeArm:
    """The exact constants of a tree model (:mod:`adaptarm.models.tree`'s ``theta`` layout)."""
    th = [Fraction(float(x)) for x in model.theta]
    n = int(th[0])
    o_par = HEADER
    o_ax, o_rot = o_par + n, o_par + 4 * n
    o_org, o_body = o_rot + 9 * n, o_rot + 12 * n
    o_fv = o_body + 10 * n
    o_fc, o_ia = o_fv + n, o_fv + 2 * n
    axes, rc, rs, r1 = [], [], [], []
    for i in range(n):
        u = tuple(th[o_ax + 3 * i + a] for a in range(3))
        r0 = tuple(tuple(th[o_rot + 9 * i + 3 * a + b] for b in range(3)) for a in range(3))
        uu = tuple(tuple(u[a] * u[b] for b in range(3)) for a in range(3))
        eye_minus = tuple(tuple((1 if a == b else 0) - uu[a][b] for b in range(3)) for a in range(3))
        skew = ((Fraction(0), -u[2], u[1]), (u[2], Fraction(0), -u[0]), (-u[1], u[0], Fraction(0)))
        axes.append(u)
        rc.append(_frac_matmul(r0, eye_minus))
        rs.append(_frac_matmul(r0, skew))
        r1.append(_frac_matmul(r0, uu))
    return TreeArm(
        n=n, parents=tuple(int(th[o_par + i]) for i in range(n)), axes=tuple(axes), rot_c=tuple(rc), rot_s=tuple(rs),
        rot_1=tuple(r1), origins=tuple(tuple(th[o_org + 3 * i + a] for a in range(3)) for i in range(n)),
        bodies=tuple(tuple(th[o_body + 10 * i + k] for k in range(10)) for i in range(n)),
        fv=tuple(th[o_fv:o_fv + n]), fc=tuple(th[o_fc:o_fc + n]), ia=tuple(th[o_ia:o_ia + n]),
        gravity=(th[2], th[3], th[4]), width=th[1], armature_estimated=th[5] > Fraction(1, 2),
        phi=tuple(Fraction(float(x)) for x in model.parameters),
    )


def applies_to(model: KernelModel) -> bool:
    """Whether ``model`` is a full tree model (the URDF kernels with their own regressor, not a base model)."""
    from ..models.urdf import TREE_KERNELS

    return model.kernels is TREE_KERNELS


def unsupported(model: KernelModel) -> str | None:
    """Why the tree form cannot certify ``model`` (None: it can): not a tree model, a zero-width
    (sign) Coulomb friction, or a geometry whose floats are not exactly orthonormal (the exact
    identity X(w, 0) = 0 then does not hold in the arithmetic of those floats)."""
    if not applies_to(model):
        return f"model {model.name!r} is not a full tree (URDF) model"
    arm = tree_arm(model)
    if arm.width == 0 and any(x != 0 for x in (*arm.fc, *arm.phi[11 * arm.n:12 * arm.n])):
        return "its Coulomb friction has zero width (sign(dq)): X has no derivative at dq = 0"
    th = [Fraction(float(x)) for x in model.theta]
    n = arm.n
    for i in range(n):
        u = arm.axes[i]
        r0 = [[th[HEADER + 4 * n + 9 * i + 3 * a + b] for b in range(3)] for a in range(3)]
        gram = [[sum((r0[k][a] * r0[k][b] for k in range(3)), Fraction(0)) for b in range(3)] for a in range(3)]
        if sum((x * x for x in u), Fraction(0)) != 1 or any(gram[a][b] != (1 if a == b else 0) for a in range(3) for b in range(3)):
            name = model.theta_names[HEADER + i].removesuffix(".parent")
            return (f"joint {name!r}'s axis or fixed rotation is not exactly orthonormal in its floats, so X(w, 0) = 0 "
                    "cannot be proved in exact arithmetic")
    if n > MAX_PROOF_JOINTS:
        return (f"{n} joints: the exact proof of X(w, 0) = 0 grows too large beyond {MAX_PROOF_JOINTS} joints (and so "
                "would the branch and bound)")
    return None


# -- the dynamics, in the arithmetic of ``ops`` ---------------------------------------------------------

def rotations(ops: Any, k: TreeArm, q: Sequence[Any]) -> list[Mat3]:
    """``R_i(q_i) = P_i cos q_i + Q_i sin q_i + W_i`` (frame i in its parent's)."""
    out = []
    for i in range(k.n):
        c, s = ops.cos(q[i]), ops.sin(q[i])
        out.append(tuple(tuple(_sum(mul(k.rot_c[i][a][b], c), mul(k.rot_s[i][a][b], s), k.rot_1[i][a][b])
                               for b in range(3)) for a in range(3)))
    return out  # type: ignore[return-value]


def _sym(k: TreeArm, x: tuple[Any, Any], y: tuple[Any, Any], same: bool) -> Vec3:
    """The polarised product ``(x_v X y_w + x_w X y_v) / 2`` of two velocity-linear vectors (``X`` the
    cross product); ``x_v X y_v`` where ``v`` and ``w`` are the same velocity (``same``)."""
    if same:
        return cross(x[0], y[0])
    return scale(k.half, vadd(cross(x[0], y[1]), cross(x[1], y[0])))


def kinematics(k: TreeArm, rots: Sequence[Mat3], v: Sequence[Any], w: Sequence[Any], acc: Sequence[Any], gravity: bool,
               same: bool = False) -> tuple[list[Vec3], list[Vec3], list[Vec3], list[Vec3]]:
    """Per body, in its frame: the angular velocities for ``v`` and ``w``, the angular acceleration and
    the linear acceleration of its origin, with every velocity product polarised (module docstring)."""
    wv: list[Vec3] = []
    ww: list[Vec3] = []
    al: list[Vec3] = []
    ac: list[Vec3] = []
    for i in range(k.n):
        p, u, r = k.parents[i], k.axes[i], rots[i]
        sv, sw = scale(v[i], u), scale(w[i], u)
        if p < 0:  # the base: at rest, accelerating upwards against gravity
            pv = pw = pal = ZERO3
            base = scale(-1, k.gravity) if gravity else ZERO3
        else:
            o = k.origins[i]
            cv, cw = cross(wv[p], o), cross(ww[p], o)
            base = vadd(ac[p], cross(al[p], o), _sym(k, (wv[p], ww[p]), (cv, cw), same))
            pv, pw, pal = matTvec(r, wv[p]), matTvec(r, ww[p]), matTvec(r, al[p])
        wv.append(vadd(pv, sv))
        ww.append(vadd(pw, sw))
        al.append(vadd(pal, scale(acc[i], u), _sym(k, (pv, pw), (sv, sw), same)))
        ac.append(matTvec(r, base))
    return wv, ww, al, ac


def body_wrench(body: Sequence[Any], wv: Vec3, ww: Vec3, al: Vec3, ac: Vec3, half: Any, same: bool) -> tuple[Vec3, Vec3]:
    """Force and moment about the frame's origin of one body of parameters ``body`` (m, h, I):
    ``f = m a + al x h + w x (w x h)``, ``n = I al + w x (I w) + h x a``, velocity products polarised."""
    m, h = body[0], (body[1], body[2], body[3])
    inertia = ((body[4], body[5], body[7]), (body[5], body[6], body[8]), (body[7], body[8], body[9]))
    if same:
        fq = cross(wv, cross(wv, h))
        nq = cross(wv, matvec(inertia, wv))
    else:
        fq = scale(half, vadd(cross(wv, cross(ww, h)), cross(ww, cross(wv, h))))
        nq = scale(half, vadd(cross(wv, matvec(inertia, ww)), cross(ww, matvec(inertia, wv))))
    f = vadd(scale(m, ac), cross(al, h), fq)
    n = vadd(matvec(inertia, al), nq, cross(h, ac))
    return f, n


def rnea(k: TreeArm, rots: Sequence[Mat3], v: Sequence[Any], w: Sequence[Any], acc: Sequence[Any],
         gravity: bool = True) -> list[Any]:
    """``M_rigid(q) acc + C(q, v) w + G(q)`` (G only with ``gravity``): the polarised Newton-Euler pass,
    with C the Christoffel form (module docstring).  Rotor inertias and friction are not included."""
    wv, ww, al, ac = kinematics(k, rots, v, w, acc, gravity)
    forces, moments = [], []
    for i in range(k.n):
        f, n = body_wrench(k.bodies[i], wv[i], ww[i], al[i], ac[i], k.half, same=False)
        forces.append(f)
        moments.append(n)
    tau: list[Any] = [0] * k.n
    for i in range(k.n - 1, -1, -1):  # children come after their parents
        tau[i] = dot(k.axes[i], moments[i])
        p = k.parents[i]
        if p >= 0:  # the child's wrench, in the parent's frame about the parent's origin
            f0 = matvec(rots[i], forces[i])
            forces[p] = vadd(forces[p], f0)
            moments[p] = vadd(moments[p], matvec(rots[i], moments[i]), cross(k.origins[i], f0))
    return tau


def friction(ops: Any, k: TreeArm, dq: Sequence[Any], fv: Sequence[Any], fc: Sequence[Any]) -> list[Any]:
    """``fv dq + fc tanh(dq / w)`` per joint (the Coulomb term only where ``fc`` is not exactly 0)."""
    return [add(mul(fv[i], dq[i]), 0 if _is(fc[i], 0) else mul(fc[i], ops.tanh_over(dq[i], k.width))) for i in range(k.n)]


def regressor_times(ops: Any, k: TreeArm, qd: Sequence[Any], dqd: Sequence[Any], ddqd: Sequence[Any]) -> list[Any]:
    """``Y(qd, dqd, ddqd) phi``: each body's wrench (its parameters from ``phi``) in the base frame,
    projected on the axis of every joint it hangs from, about that joint's origin; plus friction and
    (where estimated) rotor inertia columns."""
    n = k.n
    rots = rotations(ops, k, qd)
    wv, ww, al, ac = kinematics(k, rots, dqd, dqd, ddqd, True, same=True)
    orient: list[Mat3] = []
    pos: list[Vec3] = []
    axis: list[Vec3] = []
    wrench: list[tuple[Vec3, Vec3]] = []
    for i in range(n):
        p = k.parents[i]
        if p < 0:
            orient.append(rots[i])
            pos.append(k.origins[i])
        else:
            orient.append(matmul(orient[p], rots[i]))
            pos.append(vadd(pos[p], matvec(orient[p], k.origins[i])))
        axis.append(matvec(orient[i], k.axes[i]))
        f, m = body_wrench(k.phi[10 * i:10 * i + 10], wv[i], ww[i], al[i], ac[i], k.half, same=True)
        wrench.append((matvec(orient[i], f), matvec(orient[i], m)))
    tau: list[Any] = [0] * n
    for i in range(n):
        j = i
        while j >= 0:  # every joint body i hangs from
            f0, m0 = wrench[i]
            tau[j] = add(tau[j], dot(axis[j], vadd(m0, cross(vsub(pos[i], pos[j]), f0))))
            j = k.parents[j]
    fr = friction(ops, k, dqd, k.phi[10 * n:11 * n], k.phi[11 * n:12 * n])
    out = [add(tau[i], fr[i]) for i in range(n)]
    if k.armature_estimated:
        out = [add(out[i], mul(k.phi[12 * n + i], ddqd[i])) for i in range(n)]
    return out


def auxiliary(ops: Any, k: TreeArm, mu: Sequence[Any], qd: Sequence[Any], dqd: Sequence[Any], ddqd: Sequence[Any],
              e: Sequence[Any], r: Sequence[Any], desired: bool = True) -> list[Any]:
    """X of (3.28) in the arithmetic of ``ops`` (``k`` from :meth:`TreeArm.constants` of the same ops).

    ``desired=False`` leaves ``Yd phi`` out: it does not depend on ``z = [e; r]``, so dX/dz is the same
    without it (exactly), at a fraction of the cost.
    """
    n = k.n
    de = [sub(r[i], mul(mu[i], e[i])) for i in range(n)]
    q = [sub(qd[i], e[i]) for i in range(n)]
    dq = [sub(dqd[i], de[i]) for i in range(n)]
    a = [add(ddqd[i], mul(mu[i], de[i])) for i in range(n)]
    b = [add(dqd[i], mul(mu[i], e[i])) for i in range(n)]
    tau = rnea(k, rotations(ops, k, q), dq, b, a)
    fr = friction(ops, k, dq, k.fv, k.fc)
    x = [_sum(tau[i], mul(k.ia[i], a[i]), fr[i]) for i in range(n)]
    if desired:
        yd = regressor_times(ops, k, qd, dqd, ddqd)
        x = [sub(x[i], yd[i]) for i in range(n)]
    return x


def reduce_unit_circle(p: Any, ctx: Any, pairs: Sequence[tuple[int, int]]) -> Any:
    """``p`` (an ``fmpq_mpoly``) reduced modulo ``s^2 + c^2 - 1`` for each ``(index of s, index of c)``:
    every ``s^e`` becomes ``s^(e mod 2) (1 - c^2)^(e // 2)``.  The divisors' leading monomials ``s_i^2``
    are pairwise coprime, so they form a Groebner basis and the result is 0 exactly when ``p`` vanishes
    wherever ``cos^2 + sin^2 = 1``."""
    gens = ctx.gens()
    out = ctx.from_dict({})
    for exps, coeff in p.to_dict().items():
        exps = list(exps)
        factor = None
        for si, ci in pairs:
            e = exps[si]
            if e >= 2:
                exps[si] = e % 2
                piece = (1 - gens[ci] ** 2) ** (e // 2)
                factor = piece if factor is None else factor * piece
        term = ctx.from_dict({tuple(exps): coeff})
        out += term if factor is None else term * factor
    return out
