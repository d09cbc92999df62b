"""Any serial or branched arm of revolute joints: a kinematic tree with the standard ten inertial
parameters per body, and its dynamics as pure kernels (recursive Newton-Euler, the mass matrix,
gravity, the Christoffel-form Coriolis matrix and the joint-torque regressor).

The tree travels inside ``theta`` (one flat float vector, so that the kernels have the
:class:`~adaptarm.models.base.ModelKernels` signature and compile with the engine):

==========================  ======================================================================
entries                     meaning
==========================  ======================================================================
``n_joints``                n
``coulomb_width``           velocity scale [rad/s] of the smooth Coulomb friction ``tanh(dq / w)``
``gravity.x/y/z``           gravity in the base frame [m/s^2]
``armature_estimated``      1: the regressor has a rotor-inertia column per joint; 0: it has none
                            (the rotor inertias are then known constants of the model)
``<joint>.parent``          index of the parent joint (-1: the base)
``<joint>.axis_x/y/z``      the joint axis in its own frame (unit)
``<joint>.R00`` ... ``R22``  rotation of the joint frame at q = 0 in its parent's frame
``<joint>.x/y/z``           origin of the joint frame in its parent's frame [m]
``<body>.m, mx, my, mz,``   mass, first moments m c and inertia about the joint-frame origin, in the
``Ixx, Ixy, Iyy, Ixz,``     joint frame (Pinocchio's order of ``Inertia.toDynamicParameters``)
``Iyz, Izz``
``<joint>.fv``, ``.fc``     viscous [N m s] and Coulomb [N m] friction
``<joint>.Ia``              rotor inertia reflected to the joint (armature) [kg m^2], on M's diagonal
==========================  ======================================================================

The regressor parameters are the last ``12 n`` entries (``13 n`` with ``armature_estimated``): ten
per body, then ``fv`` and ``fc`` per joint (then ``Ia``); ``Y(q, dq, ddq) @ phi`` is the inverse
dynamics (less ``Ia ddq`` when the rotor inertias are not estimated).  Conventions: a frame ``i`` is its joint's
frame after the rotation ``q_i`` about ``axis_i``; velocities and accelerations are expressed in
it; gravity enters as an upward acceleration of the base.
"""

from __future__ import annotations

import numpy as np

from .._kernel import kernel
from .._validation import FloatArray

HEADER = 6  # n_joints, coulomb_width, gravity (3), armature_estimated
PER_JOINT_GEOMETRY = 1 + 3 + 9 + 3  # parent, axis, rotation, origin
BODY_PARAMETERS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
COMPLEX_STEP = 1e-30  # complex-step differentiation of M(q): exact to round-off, no cancellation


@kernel
def _layout(theta):  # type: ignore[no-untyped-def]
    """``n`` and the offsets in ``theta`` of the parents, axes, rotations, origins, bodies, fv and fc
    (the rotor inertias follow fc):
    the kernels index ``theta`` directly (array views cost more than the arithmetic in compiled code)."""
    n = int(theta[0])
    o_par = HEADER
    o_ax = o_par + n
    o_rot = o_ax + 3 * n
    o_org = o_rot + 9 * n
    o_body = o_org + 3 * n
    o_fv = o_body + 10 * n
    return n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fv + n


@kernel
def _cross(ax, ay, az, bx, by, bz):  # type: ignore[no-untyped-def]
    """``a x b`` on scalars (a tuple: no array is allocated in compiled code)."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@kernel
def _rot(r, i, x, y, z):  # type: ignore[no-untyped-def]
    """``R_i v`` for the rotation in rows 0-2 of ``r[i]`` (scalars in and out)."""
    return (r[i, 0, 0] * x + r[i, 0, 1] * y + r[i, 0, 2] * z, r[i, 1, 0] * x + r[i, 1, 1] * y + r[i, 1, 2] * z,
            r[i, 2, 0] * x + r[i, 2, 1] * y + r[i, 2, 2] * z)


@kernel
def _rot_t(r, i, x, y, z):  # type: ignore[no-untyped-def]
    """``R_i^T v``."""
    return (r[i, 0, 0] * x + r[i, 1, 0] * y + r[i, 2, 0] * z, r[i, 0, 1] * x + r[i, 1, 1] * y + r[i, 2, 1] * z,
            r[i, 0, 2] * x + r[i, 1, 2] * y + r[i, 2, 2] * z)


@kernel
def _wrench_to_parent(r, i, ox, oy, oz, f0, f1, f2, n0, n1, n2):  # type: ignore[no-untyped-def]
    """Frame ``i``'s wrench (force, moment about its origin) in its parent's frame, about the
    parent's origin: ``(R f, R n + o x R f)``."""
    g0, g1, g2 = _rot(r, i, f0, f1, f2)
    m0, m1, m2 = _rot(r, i, n0, n1, n2)
    x0, x1, x2 = _cross(ox, oy, oz, g0, g1, g2)
    return g0, g1, g2, m0 + x0, m1 + x1, m2 + x2


@kernel
def _frames(theta, q, rots):  # type: ignore[no-untyped-def]
    """``rots[i] = R0_i Rot(axis_i, q_i)`` (Rodrigues): frame ``i`` in its parent's, in ``q``'s dtype."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    for i in range(n):
        c, s = np.cos(q[i]), np.sin(q[i])
        t = 1.0 - c
        x, y, z = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        r00, r01, r02 = t * x * x + c, t * x * y - s * z, t * x * z + s * y
        r10, r11, r12 = t * x * y + s * z, t * y * y + c, t * y * z - s * x
        r20, r21, r22 = t * x * z - s * y, t * y * z + s * x, t * z * z + c
        for a in range(3):
            b0, b1, b2 = theta[o_rot + 9 * i + 3 * a + 0], theta[o_rot + 9 * i + 3 * a + 1], theta[o_rot + 9 * i + 3 * a + 2]
            rots[i, a, 0] = b0 * r00 + b1 * r10 + b2 * r20
            rots[i, a, 1] = b0 * r01 + b1 * r11 + b2 * r21
            rots[i, a, 2] = b0 * r02 + b1 * r12 + b2 * r22


@kernel
def _forward(theta, q, dq, ddq, with_gravity, work):  # type: ignore[no-untyped-def]
    """The forward pass, into ``work[i]`` (rows 0-2: frame ``i``'s rotation in its parent; 3, 4, 5: its
    angular velocity, angular acceleration and the linear acceleration of its origin (classical), in
    its own frame).  One work array for all: in compiled code an allocation or a view costs more
    than a body's arithmetic."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    _frames(theta, q, work)
    g = 1.0 if with_gravity else 0.0
    for i in range(n):
        p = int(theta[o_par + i])
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        sx, sy, sz = ux * dq[i], uy * dq[i], uz * dq[i]
        if p < 0:  # the base: at rest, accelerating upwards against gravity
            bx, by, bz = -g * theta[2], -g * theta[3], -g * theta[4]
            wpx, wpy, wpz = 0.0 * sx, 0.0 * sy, 0.0 * sz
            apx, apy, apz = 0.0 * sx, 0.0 * sy, 0.0 * sz
        else:
            ox, oy, oz = theta[o_org + 3 * i], theta[o_org + 3 * i + 1], theta[o_org + 3 * i + 2]
            w0, w1, w2 = work[p, 3, 0], work[p, 3, 1], work[p, 3, 2]
            a0, a1, a2 = work[p, 4, 0], work[p, 4, 1], work[p, 4, 2]
            cx, cy, cz = _cross(w0, w1, w2, ox, oy, oz)
            c1x, c1y, c1z = _cross(a0, a1, a2, ox, oy, oz)
            c2x, c2y, c2z = _cross(w0, w1, w2, cx, cy, cz)
            bx, by, bz = work[p, 5, 0] + c1x + c2x, work[p, 5, 1] + c1y + c2y, work[p, 5, 2] + c1z + c2z
            # parent quantities in this frame: r^T v
            wpx, wpy, wpz = _rot_t(work, i, w0, w1, w2)
            apx, apy, apz = _rot_t(work, i, a0, a1, a2)
        kx, ky, kz = _cross(wpx, wpy, wpz, sx, sy, sz)
        work[i, 3, 0], work[i, 3, 1], work[i, 3, 2] = wpx + sx, wpy + sy, wpz + sz
        work[i, 4, 0], work[i, 4, 1], work[i, 4, 2] = apx + ux * ddq[i] + kx, apy + uy * ddq[i] + ky, apz + uz * ddq[i] + kz
        work[i, 5, 0], work[i, 5, 1], work[i, 5, 2] = _rot_t(work, i, bx, by, bz)


@kernel
def tree_rnea(theta, q, dq, ddq, with_gravity):  # type: ignore[no-untyped-def]
    """Inverse dynamics of the rigid bodies (recursive Newton-Euler), friction excluded."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    like = q[0] * 0.0 + dq[0] * 0.0 + ddq[0] * 0.0
    work = np.zeros((n, 8, 3)) + like  # per frame: rotation (3 rows), w, al, acc, force, moment
    _forward(theta, q, dq, ddq, with_gravity, work)
    for i in range(n):
        ob = o_body + 10 * i
        m, hx, hy, hz = theta[ob], theta[ob + 1], theta[ob + 2], theta[ob + 3]
        w0, w1, w2 = work[i, 3, 0], work[i, 3, 1], work[i, 3, 2]
        a0, a1, a2 = work[i, 4, 0], work[i, 4, 1], work[i, 4, 2]
        c0, c1, c2 = work[i, 5, 0], work[i, 5, 1], work[i, 5, 2]
        # f = m a + al x h + w x (w x h);  n = I al + w x (I w) + h x a
        p0, p1, p2 = _cross(a0, a1, a2, hx, hy, hz)
        k0, k1, k2 = _cross(w0, w1, w2, hx, hy, hz)
        r0, r1, r2 = _cross(w0, w1, w2, k0, k1, k2)
        work[i, 6, 0] += m * c0 + p0 + r0
        work[i, 6, 1] += m * c1 + p1 + r1
        work[i, 6, 2] += m * c2 + p2 + r2
        iw0 = theta[ob + 4] * w0 + theta[ob + 5] * w1 + theta[ob + 7] * w2
        iw1 = theta[ob + 5] * w0 + theta[ob + 6] * w1 + theta[ob + 8] * w2
        iw2 = theta[ob + 7] * w0 + theta[ob + 8] * w1 + theta[ob + 9] * w2
        j0, j1, j2 = _cross(w0, w1, w2, iw0, iw1, iw2)
        e0, e1, e2 = _cross(hx, hy, hz, c0, c1, c2)
        work[i, 7, 0] += theta[ob + 4] * a0 + theta[ob + 5] * a1 + theta[ob + 7] * a2 + j0 + e0
        work[i, 7, 1] += theta[ob + 5] * a0 + theta[ob + 6] * a1 + theta[ob + 8] * a2 + j1 + e1
        work[i, 7, 2] += theta[ob + 7] * a0 + theta[ob + 8] * a1 + theta[ob + 9] * a2 + j2 + e2
    tau = np.zeros(n) + like
    for i in range(n - 1, -1, -1):
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        tau[i] = ux * work[i, 7, 0] + uy * work[i, 7, 1] + uz * work[i, 7, 2]
        p = int(theta[o_par + i])
        if p >= 0:  # the child's wrench, in the parent's frame about the parent's origin
            g0, g1, g2, m0, m1, m2 = _wrench_to_parent(
                work, i, theta[o_org + 3 * i], theta[o_org + 3 * i + 1], theta[o_org + 3 * i + 2],
                work[i, 6, 0], work[i, 6, 1], work[i, 6, 2], work[i, 7, 0], work[i, 7, 1], work[i, 7, 2])
            work[p, 6, 0] += g0
            work[p, 6, 1] += g1
            work[p, 6, 2] += g2
            work[p, 7, 0] += m0
            work[p, 7, 1] += m1
            work[p, 7, 2] += m2
    return tau


@kernel
def tree_inertia(theta, q):  # type: ignore[no-untyped-def]
    """M(q) by the composite-rigid-body algorithm: each subtree's ten inertial parameters are carried
    into its parent's frame, then a unit acceleration of joint ``i`` moves the composite of subtree
    ``i`` and its wrench, carried towards the base, gives column ``i`` (and row ``i``)."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    like = q[0] * 0.0
    rots = np.zeros((n, 3, 3)) + like
    _frames(theta, q, rots)
    comp = np.zeros((n, 10)) + like  # (m, h, I about the origin) of each subtree, in its own frame
    for i in range(n):
        for k in range(10):
            comp[i, k] = theta[o_body + 10 * i + k]
    for i in range(n - 1, -1, -1):
        p = int(theta[o_par + i])
        if p < 0:
            continue
        m = comp[i, 0]
        ox, oy, oz = theta[o_org + 3 * i], theta[o_org + 3 * i + 1], theta[o_org + 3 * i + 2]
        # h' = R h + m o
        hx, hy, hz = _rot(rots, i, comp[i, 1], comp[i, 2], comp[i, 3])
        # I' = R I R^T + m (|o|^2 1 - o o^T) + 2 (Rh . o) 1 - o (Rh)^T - (Rh) o^T   (parallel axes)
        i00, i01, i11, i02, i12, i22 = comp[i, 4], comp[i, 5], comp[i, 6], comp[i, 7], comp[i, 8], comp[i, 9]
        a00 = rots[i, 0, 0] * i00 + rots[i, 0, 1] * i01 + rots[i, 0, 2] * i02  # (R I) entries
        a01 = rots[i, 0, 0] * i01 + rots[i, 0, 1] * i11 + rots[i, 0, 2] * i12
        a02 = rots[i, 0, 0] * i02 + rots[i, 0, 1] * i12 + rots[i, 0, 2] * i22
        a10 = rots[i, 1, 0] * i00 + rots[i, 1, 1] * i01 + rots[i, 1, 2] * i02
        a11 = rots[i, 1, 0] * i01 + rots[i, 1, 1] * i11 + rots[i, 1, 2] * i12
        a12 = rots[i, 1, 0] * i02 + rots[i, 1, 1] * i12 + rots[i, 1, 2] * i22
        a20 = rots[i, 2, 0] * i00 + rots[i, 2, 1] * i01 + rots[i, 2, 2] * i02
        a21 = rots[i, 2, 0] * i01 + rots[i, 2, 1] * i11 + rots[i, 2, 2] * i12
        a22 = rots[i, 2, 0] * i02 + rots[i, 2, 1] * i12 + rots[i, 2, 2] * i22
        oo = ox * ox + oy * oy + oz * oz
        ho = 2.0 * (hx * ox + hy * oy + hz * oz)
        comp[p, 0] += m
        comp[p, 1] += hx + m * ox
        comp[p, 2] += hy + m * oy
        comp[p, 3] += hz + m * oz
        comp[p, 4] += a00 * rots[i, 0, 0] + a01 * rots[i, 0, 1] + a02 * rots[i, 0, 2] + m * (oo - ox * ox) + ho - 2.0 * ox * hx
        comp[p, 5] += a00 * rots[i, 1, 0] + a01 * rots[i, 1, 1] + a02 * rots[i, 1, 2] - m * ox * oy - ox * hy - hx * oy
        comp[p, 6] += a10 * rots[i, 1, 0] + a11 * rots[i, 1, 1] + a12 * rots[i, 1, 2] + m * (oo - oy * oy) + ho - 2.0 * oy * hy
        comp[p, 7] += a00 * rots[i, 2, 0] + a01 * rots[i, 2, 1] + a02 * rots[i, 2, 2] - m * ox * oz - ox * hz - hx * oz
        comp[p, 8] += a10 * rots[i, 2, 0] + a11 * rots[i, 2, 1] + a12 * rots[i, 2, 2] - m * oy * oz - oy * hz - hy * oz
        comp[p, 9] += a20 * rots[i, 2, 0] + a21 * rots[i, 2, 1] + a22 * rots[i, 2, 2] + m * (oo - oz * oz) + ho - 2.0 * oz * hz
    mass = np.zeros((n, n)) + like
    for i in range(n):
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        # the composite's wrench under a unit acceleration of joint i: f = u x h, n = I u
        f0, f1, f2 = _cross(ux, uy, uz, comp[i, 1], comp[i, 2], comp[i, 3])
        n0 = comp[i, 4] * ux + comp[i, 5] * uy + comp[i, 7] * uz
        n1 = comp[i, 5] * ux + comp[i, 6] * uy + comp[i, 8] * uz
        n2 = comp[i, 7] * ux + comp[i, 8] * uy + comp[i, 9] * uz
        mass[i, i] = ux * n0 + uy * n1 + uz * n2 + theta[o_fc + n + i]  # + the rotor's inertia
        j = i
        p = int(theta[o_par + j])
        while p >= 0:
            f0, f1, f2, n0, n1, n2 = _wrench_to_parent(
                rots, j, theta[o_org + 3 * j], theta[o_org + 3 * j + 1], theta[o_org + 3 * j + 2], f0, f1, f2, n0, n1, n2)
            value = theta[o_ax + 3 * p + 0] * n0 + theta[o_ax + 3 * p + 1] * n1 + theta[o_ax + 3 * p + 2] * n2
            mass[p, i] = value
            mass[i, p] = value
            j = p
            p = int(theta[o_par + j])
    return mass


@kernel
def tree_gravity(theta, q):  # type: ignore[no-untyped-def]
    n = int(theta[0])
    return tree_rnea(theta, q, np.zeros(n), np.zeros(n), True)


@kernel
def tree_coriolis(theta, q, dq):  # type: ignore[no-untyped-def]
    """C(q, dq) in the Christoffel form, so that dM/dt - 2C is skew-symmetric:
    ``C_ij = sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k / 2``, with dM/dq_k by complex-step
    differentiation of :func:`tree_inertia` (exact to round-off)."""
    n = int(theta[0])
    dm = np.zeros((n, n, n))
    for k in range(n):
        qc = q + 0j
        qc[k] += 1j * COMPLEX_STEP
        dm[k] = np.imag(tree_inertia(theta, qc)) / COMPLEX_STEP
    c = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += 0.5 * (dm[k, i, j] + dm[j, i, k] - dm[i, j, k]) * dq[k]
            c[i, j] = s
    return c


@kernel
def tree_bias(theta, q, dq):  # type: ignore[no-untyped-def]
    """``C(q, dq) dq + G(q) + F(dq)`` by one Newton-Euler pass (what the simulated plant needs)."""
    n = int(theta[0])
    return tree_rnea(theta, q, dq, np.zeros(n), True) + tree_friction(theta, dq)


@kernel
def tree_friction(theta, dq):  # type: ignore[no-untyped-def]
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    width = theta[1]
    out = np.zeros(n)
    for i in range(n):
        fv, fc = theta[o_fv + i], theta[o_fc + i]
        out[i] = fv * dq[i] + (fc * np.tanh(dq[i] / width) if width > 0.0 else fc * np.sign(dq[i]))
    return out


@kernel
def _motion_to_child(r, i, ox, oy, oz, w0, w1, w2, v0, v1, v2):  # type: ignore[no-untyped-def]
    """A spatial motion (angular, linear at the parent's origin) in parent coordinates, seen in
    frame ``i`` (linear at its origin): ``(R^T w, R^T (v - o x w))``."""
    x0, x1, x2 = _cross(ox, oy, oz, w0, w1, w2)
    a0, a1, a2 = _rot_t(r, i, w0, w1, w2)
    b0, b1, b2 = _rot_t(r, i, v0 - x0, v1 - x1, v2 - x2)
    return a0, a1, a2, b0, b1, b2


@kernel
def _inertia_to_parent(r, i, ox, oy, oz, ia, blocks, art, p):  # type: ignore[no-untyped-def]
    """``art[p] += X^T ia X``: a spatial inertia ``[[A, B], [B^T, C]]`` of frame ``i`` about its
    origin, in its parent's frame about the parent's origin.  Rotated blockwise (``A' = R A R^T``, ...),
    then shifted by ``S = o x``: ``[[A' - B' S + S B'^T - S C' S, B' + S C'], [., C']]``."""
    for blk in range(3):  # A, B, C rotated: blocks[0..2]
        ra, ca = (0, 0) if blk == 0 else ((0, 3) if blk == 1 else (3, 3))
        for a in range(3):
            for b in range(3):
                s = 0.0
                for k in range(3):
                    s += (r[i, a, 0] * ia[ra + 0, ca + k] + r[i, a, 1] * ia[ra + 1, ca + k]
                          + r[i, a, 2] * ia[ra + 2, ca + k]) * r[i, b, k]
                blocks[blk, a, b] = s
    # blocks[3] = B' + S C' (column j: B'_j + o x C'_j)
    for j in range(3):
        x0, x1, x2 = _cross(ox, oy, oz, blocks[2, 0, j], blocks[2, 1, j], blocks[2, 2, j])
        blocks[3, 0, j] = blocks[1, 0, j] + x0
        blocks[3, 1, j] = blocks[1, 1, j] + x1
        blocks[3, 2, j] = blocks[1, 2, j] + x2
    for a in range(3):
        for b in range(3):
            art[p, a, 3 + b] += blocks[3, a, b]
            art[p, 3 + b, a] += blocks[3, a, b]
            art[p, 3 + a, 3 + b] += blocks[2, a, b]
    # top left A' - (B' + S C') S + S B'^T: row a of -M S is o x (row a of M); column a of S B'^T is
    # o x (row a of B')
    for a in range(3):
        y0, y1, y2 = _cross(ox, oy, oz, blocks[3, a, 0], blocks[3, a, 1], blocks[3, a, 2])
        z0, z1, z2 = _cross(ox, oy, oz, blocks[1, a, 0], blocks[1, a, 1], blocks[1, a, 2])
        art[p, a, 0] += blocks[0, a, 0] + y0
        art[p, a, 1] += blocks[0, a, 1] + y1
        art[p, a, 2] += blocks[0, a, 2] + y2
        art[p, 0, a] += z0
        art[p, 1, a] += z1
        art[p, 2, a] += z2

@kernel
def tree_forward_dynamics(theta, q, dq, tau):  # type: ignore[no-untyped-def]
    """``ddq = M(q)^-1 (tau - C dq - G - F)`` by the articulated-body algorithm (Featherstone), in
    O(n): no mass matrix is formed or factorised.  Spatial vectors are (angular, linear) in each
    joint's frame about its origin; the rotor inertias add to each joint's articulated inertia
    ``D_i`` (as ``Ia`` adds to ``M``'s diagonal).  A singular articulated inertia gives NaN."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    rots = np.zeros((n, 3, 3))
    _frames(theta, q, rots)
    vel = np.zeros((n, 6))  # spatial velocity
    cor = np.zeros((n, 6))  # velocity-product acceleration v x S dq
    art = np.zeros((n, 6, 6))  # articulated inertia
    pb = np.zeros((n, 6))  # articulated bias force
    uu = np.zeros((n, 6))  # U = I^A S
    dd = np.zeros(n)
    ui = tau - tree_friction(theta, dq)
    for i in range(n):
        p = int(theta[o_par + i])
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        w0, w1, w2, v0, v1, v2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if p >= 0:
            w0, w1, w2, v0, v1, v2 = _motion_to_child(rots, i, theta[o_org + 3 * i], theta[o_org + 3 * i + 1],
                                                      theta[o_org + 3 * i + 2], vel[p, 0], vel[p, 1], vel[p, 2],
                                                      vel[p, 3], vel[p, 4], vel[p, 5])
        sx, sy, sz = ux * dq[i], uy * dq[i], uz * dq[i]
        w0, w1, w2 = w0 + sx, w1 + sy, w2 + sz
        vel[i, 0], vel[i, 1], vel[i, 2], vel[i, 3], vel[i, 4], vel[i, 5] = w0, w1, w2, v0, v1, v2
        # c = v x (S dq) = (w x s, vo x s)
        cor[i, 0], cor[i, 1], cor[i, 2] = _cross(w0, w1, w2, sx, sy, sz)
        cor[i, 3], cor[i, 4], cor[i, 5] = _cross(v0, v1, v2, sx, sy, sz)
        ob = o_body + 10 * i
        m, hx, hy, hz = theta[ob], theta[ob + 1], theta[ob + 2], theta[ob + 3]
        # the body's spatial inertia [[I_o, S(h)], [S(h)^T, m 1]]
        art[i, 0, 0], art[i, 0, 1], art[i, 1, 1] = theta[ob + 4], theta[ob + 5], theta[ob + 6]
        art[i, 0, 2], art[i, 1, 2], art[i, 2, 2] = theta[ob + 7], theta[ob + 8], theta[ob + 9]
        art[i, 1, 0], art[i, 2, 0], art[i, 2, 1] = theta[ob + 5], theta[ob + 7], theta[ob + 8]
        art[i, 0, 4], art[i, 0, 5], art[i, 1, 3], art[i, 1, 5], art[i, 2, 3], art[i, 2, 4] = -hz, hy, hz, -hx, -hy, hx
        for a in range(3):
            for b in range(3, 6):
                art[i, b, a] = art[i, a, b]
            art[i, 3 + a, 3 + a] = m
        # bias force v x* (I v): momentum (L, P) = (I_o w + h x vo, m vo - h x w)
        k0, k1, k2 = _cross(hx, hy, hz, v0, v1, v2)
        l0 = theta[ob + 4] * w0 + theta[ob + 5] * w1 + theta[ob + 7] * w2 + k0
        l1 = theta[ob + 5] * w0 + theta[ob + 6] * w1 + theta[ob + 8] * w2 + k1
        l2 = theta[ob + 7] * w0 + theta[ob + 8] * w1 + theta[ob + 9] * w2 + k2
        j0, j1, j2 = _cross(hx, hy, hz, w0, w1, w2)
        p0, p1, p2 = m * v0 - j0, m * v1 - j1, m * v2 - j2
        a0, a1, a2 = _cross(w0, w1, w2, l0, l1, l2)
        b0, b1, b2 = _cross(v0, v1, v2, p0, p1, p2)
        pb[i, 0], pb[i, 1], pb[i, 2] = a0 + b0, a1 + b1, a2 + b2
        pb[i, 3], pb[i, 4], pb[i, 5] = _cross(w0, w1, w2, p0, p1, p2)
    tmp = np.zeros((6, 6))
    blocks = np.zeros((4, 3, 3))
    f = np.zeros(6)
    for i in range(n - 1, -1, -1):
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        for a in range(6):
            uu[i, a] = art[i, a, 0] * ux + art[i, a, 1] * uy + art[i, a, 2] * uz
        dd[i] = ux * uu[i, 0] + uy * uu[i, 1] + uz * uu[i, 2] + theta[o_fc + n + i]  # + the rotor's inertia
        ui[i] -= ux * pb[i, 0] + uy * pb[i, 1] + uz * pb[i, 2]
        p = int(theta[o_par + i])
        if p < 0:
            continue
        # what the parent sees: I^a = I^A - U U^T / D and p^a = p^A + I^a c + U u / D, carried to its frame
        ratio = ui[i] / dd[i]
        for a in range(6):
            for b in range(6):
                tmp[a, b] = art[i, a, b] - uu[i, a] * uu[i, b] / dd[i]
        for a in range(6):
            s = pb[i, a] + uu[i, a] * ratio
            for b in range(6):
                s += tmp[a, b] * cor[i, b]
            f[a] = s
        ox, oy, oz = theta[o_org + 3 * i], theta[o_org + 3 * i + 1], theta[o_org + 3 * i + 2]
        g0, g1, g2, m0, m1, m2 = _wrench_to_parent(rots, i, ox, oy, oz, f[3], f[4], f[5], f[0], f[1], f[2])
        pb[p, 0] += m0
        pb[p, 1] += m1
        pb[p, 2] += m2
        pb[p, 3] += g0
        pb[p, 4] += g1
        pb[p, 5] += g2
        _inertia_to_parent(rots, i, ox, oy, oz, tmp, blocks, art, p)
    ddq = np.zeros(n)
    acc = np.zeros((n, 6))
    for i in range(n):
        p = int(theta[o_par + i])
        ux, uy, uz = theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2]
        if p < 0:  # the base accelerates upwards against gravity
            a0, a1, a2, a3, a4, a5 = _motion_to_child(rots, i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                      -theta[2], -theta[3], -theta[4])
        else:
            a0, a1, a2, a3, a4, a5 = _motion_to_child(rots, i, theta[o_org + 3 * i], theta[o_org + 3 * i + 1],
                                                      theta[o_org + 3 * i + 2], acc[p, 0], acc[p, 1], acc[p, 2],
                                                      acc[p, 3], acc[p, 4], acc[p, 5])
        a0, a1, a2, a3, a4, a5 = a0 + cor[i, 0], a1 + cor[i, 1], a2 + cor[i, 2], a3 + cor[i, 3], a4 + cor[i, 4], a5 + cor[i, 5]
        s = uu[i, 0] * a0 + uu[i, 1] * a1 + uu[i, 2] * a2 + uu[i, 3] * a3 + uu[i, 4] * a4 + uu[i, 5] * a5
        ddq[i] = (ui[i] - s) / dd[i]
        acc[i, 0], acc[i, 1], acc[i, 2] = a0 + ux * ddq[i], a1 + uy * ddq[i], a2 + uz * ddq[i]
        acc[i, 3], acc[i, 4], acc[i, 5] = a3, a4, a5
    return ddq


@kernel
def tree_regressor(theta, q, dq, ddq):  # type: ignore[no-untyped-def]
    """``Y(q, dq, ddq)`` (n x 12 n): ten columns per body (m, m c, inertia about the joint-frame
    origin), then fv and fc per joint; ``Y @ phi = M ddq + C dq + G + F``.

    Each body's wrench, linear in its ten parameters, is formed in its own frame, turned into the
    base frame, and projected on every ancestor's axis about that joint's origin:
    ``Y[j, col] = z_j . n_col + f_col . (z_j x (p_i - p_j))``."""
    n, o_par, o_ax, o_rot, o_org, o_body, o_fv, o_fc = _layout(theta)
    work = np.zeros((n, 8, 3))
    _forward(theta, q, dq, ddq, True, work)
    # base-frame orientation, origin and axis of every frame
    r0 = np.zeros((n, 3, 3))  # base-frame orientation, origin and axis of every frame
    pos = np.zeros((n, 3))
    z = np.zeros((n, 3))
    for i in range(n):
        p = int(theta[o_par + i])
        if p < 0:
            for a in range(3):
                for b in range(3):
                    r0[i, a, b] = work[i, a, b]
        else:
            for a in range(3):
                for b in range(3):
                    r0[i, a, b] = r0[p, a, 0] * work[i, 0, b] + r0[p, a, 1] * work[i, 1, b] + r0[p, a, 2] * work[i, 2, b]
            dx, dy, dz = _rot(r0, p, theta[o_org + 3 * i], theta[o_org + 3 * i + 1], theta[o_org + 3 * i + 2])
            pos[i, 0], pos[i, 1], pos[i, 2] = pos[p, 0] + dx, pos[p, 1] + dy, pos[p, 2] + dz
        z[i, 0], z[i, 1], z[i, 2] = _rot(r0, i, theta[o_ax + 3 * i], theta[o_ax + 3 * i + 1], theta[o_ax + 3 * i + 2])
    armature = theta[5] > 0.5
    y = np.zeros((n, (13 if armature else 12) * n))
    blk = np.zeros((10, 6))  # per parameter: force, moment (body frame)
    base = np.zeros((10, 6))  # the same in the base frame
    for i in range(n):
        w0, w1, w2 = work[i, 3, 0], work[i, 3, 1], work[i, 3, 2]
        a0, a1, a2 = work[i, 4, 0], work[i, 4, 1], work[i, 4, 2]
        c0, c1, c2 = work[i, 5, 0], work[i, 5, 1], work[i, 5, 2]
        blk[:] = 0.0
        blk[0, 0], blk[0, 1], blk[0, 2] = c0, c1, c2  # m: f = a
        # h_x, h_y, h_z: f = al x e + w x (w x e), n = e x a
        e = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        for col in range(3):
            ex, ey, ez = e[col]
            p0, p1, p2 = _cross(a0, a1, a2, ex, ey, ez)
            k0, k1, k2 = _cross(w0, w1, w2, ex, ey, ez)
            s0, s1, s2 = _cross(w0, w1, w2, k0, k1, k2)
            t0, t1, t2 = _cross(ex, ey, ez, c0, c1, c2)
            blk[1 + col, 0], blk[1 + col, 1], blk[1 + col, 2] = p0 + s0, p1 + s1, p2 + s2
            blk[1 + col, 3], blk[1 + col, 4], blk[1 + col, 5] = t0, t1, t2
        # inertia entries (Ixx, Ixy, Iyy, Ixz, Iyz, Izz): n = E al + w x (E w), E the entry's pattern
        for col in range(6):
            if col == 0:
                ea, eb, ec, fa, fb, fc_ = a0, 0.0, 0.0, w0, 0.0, 0.0
            elif col == 1:
                ea, eb, ec, fa, fb, fc_ = a1, a0, 0.0, w1, w0, 0.0
            elif col == 2:
                ea, eb, ec, fa, fb, fc_ = 0.0, a1, 0.0, 0.0, w1, 0.0
            elif col == 3:
                ea, eb, ec, fa, fb, fc_ = a2, 0.0, a0, w2, 0.0, w0
            elif col == 4:
                ea, eb, ec, fa, fb, fc_ = 0.0, a2, a1, 0.0, w2, w1
            else:
                ea, eb, ec, fa, fb, fc_ = 0.0, 0.0, a2, 0.0, 0.0, w2
            j0, j1, j2 = _cross(w0, w1, w2, fa, fb, fc_)
            blk[4 + col, 3], blk[4 + col, 4], blk[4 + col, 5] = ea + j0, eb + j1, ec + j2
        for col in range(10):
            for half in range(2):
                k = 3 * half
                base[col, k], base[col, k + 1], base[col, k + 2] = _rot(r0, i, blk[col, k], blk[col, k + 1], blk[col, k + 2])
        j = i
        while j >= 0:
            zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
            ux, uy, uz = _cross(zx, zy, zz, pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2])
            for col in range(10):
                y[j, 10 * i + col] = (zx * base[col, 3] + zy * base[col, 4] + zz * base[col, 5]
                                      + ux * base[col, 0] + uy * base[col, 1] + uz * base[col, 2])
            j = int(theta[o_par + j])
    width = theta[1]
    for i in range(n):
        y[i, 10 * n + i] = dq[i]
        y[i, 11 * n + i] = np.tanh(dq[i] / width) if width > 0.0 else np.sign(dq[i])
        if armature:
            y[i, 12 * n + i] = ddq[i]
    return y


@kernel
def tree_regressor_parameters(theta):  # type: ignore[no-untyped-def]
    n = int(theta[0])
    if theta[5] > 0.5:
        return theta[theta.shape[0] - 13 * n:].copy()
    return theta[theta.shape[0] - 13 * n:theta.shape[0] - n].copy()


@kernel
def _base_tail(theta):  # type: ignore[no-untyped-def]
    """``(count, offset of the column indices, offset of beta)`` of a base model's theta, whose last
    entries are ``columns (b), beta (b), b``."""
    b = int(theta[theta.shape[0] - 1])
    start = theta.shape[0] - 1 - 2 * b
    return b, start, start + b


@kernel
def base_regressor(theta, q, dq, ddq):  # type: ignore[no-untyped-def]
    """``Y_b(q, dq, ddq)``: the tree regressor's independent columns (``Y_b beta = Y phi``)."""
    y = tree_regressor(theta, q, dq, ddq)
    b, cols, _ = _base_tail(theta)
    out = np.zeros((y.shape[0], b))
    for j in range(b):
        c = int(theta[cols + j])
        for i in range(y.shape[0]):
            out[i, j] = y[i, c]
    return out


@kernel
def base_regressor_parameters(theta):  # type: ignore[no-untyped-def]
    b, _, start = _base_tail(theta)
    return theta[start:start + b].copy()


def pack_theta(parents: list[int], axes: FloatArray, rotations: FloatArray, origins: FloatArray, bodies: FloatArray,
               fv: FloatArray, fc: FloatArray, gravity: FloatArray, coulomb_width: float,
               armature: FloatArray | None = None, armature_estimated: bool = False) -> FloatArray:
    """The flat ``theta`` of a tree (see the module docstring).  Joints come parents first (each
    parent's index below its children's, as Pinocchio orders them): the kernels rely on it."""
    n = len(parents)
    for i, p in enumerate(parents):
        if not -1 <= p < i:
            raise ValueError(f"joint {i}'s parent {p} must be -1 (the base) or an earlier joint")
    ia = np.zeros(n) if armature is None else np.asarray(armature, float)
    return np.concatenate(([float(n), float(coulomb_width)], np.asarray(gravity, float), [float(armature_estimated)],
                           np.asarray(parents, float), np.asarray(axes, float).ravel(),
                           np.asarray(rotations, float).ravel(), np.asarray(origins, float).ravel(),
                           np.asarray(bodies, float).ravel(), np.asarray(fv, float), np.asarray(fc, float), ia))


def theta_names(joints: tuple[str, ...], bodies: tuple[str, ...]) -> tuple[str, ...]:
    names = ["n_joints", "coulomb_width", "gravity.x", "gravity.y", "gravity.z", "armature_estimated"]
    names += [f"{j}.parent" for j in joints]
    names += [f"{j}.axis_{c}" for j in joints for c in "xyz"]
    names += [f"{j}.R{r}{c}" for j in joints for r in range(3) for c in range(3)]
    names += [f"{j}.{c}" for j in joints for c in "xyz"]
    return (*names, *parameter_names(joints, bodies, armature=True))


def parameter_names(joints: tuple[str, ...], bodies: tuple[str, ...], armature: bool = False) -> tuple[str, ...]:
    """The regressor parameters' names (with ``armature``: the rotor inertias ``<joint>.Ia`` too)."""
    return (*(f"{b}.{p}" for b in bodies for p in BODY_PARAMETERS), *(f"{j}.fv" for j in joints),
            *(f"{j}.fc" for j in joints), *((f"{j}.Ia" for j in joints) if armature else ()))


def parameter_units(n: int, armature: bool = False) -> tuple[str, ...]:
    body = ("kg", "kg m", "kg m", "kg m", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2")
    return (*(body * n), *(("N m s",) * n), *(("N m",) * n), *((("kg m^2",) * n) if armature else ()))
