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
``<joint>.parent``          index of the parent joint (-1: the base)
``<joint>.axis_x/y/z``      the joint axis in its own frame (unit)
``<joint>.R00`` ... ``R22``  rotation of the joint frame at q = 0 in its parent's frame
``<joint>.x/y/z``           origin of the joint frame in its parent's frame [m]
``<body>.m, mx, my, mz,``   mass, first moments m c and inertia about the joint-frame origin, in the
``Ixx, Ixy, Iyy, Ixz,``     joint frame (Pinocchio's order of ``Inertia.toDynamicParameters``)
``Iyz, Izz``
``<joint>.fv``, ``.fc``     viscous [N m s] and Coulomb [N m] friction
==========================  ======================================================================

The regressor parameters are the last ``12 n`` entries: ten per body, then ``fv`` and ``fc`` per
joint; ``Y(q, dq, ddq) @ phi`` is the inverse dynamics.  Conventions: a frame ``i`` is its joint's
frame after the rotation ``q_i`` about ``axis_i``; velocities and accelerations are expressed in
it; gravity enters as an upward acceleration of the base.
"""

from __future__ import annotations

import numpy as np

from .._kernel import kernel
from .._validation import FloatArray

HEADER = 5  # n_joints, coulomb_width, gravity (3)
PER_JOINT_GEOMETRY = 1 + 3 + 9 + 3  # parent, axis, rotation, origin
BODY_PARAMETERS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
COMPLEX_STEP = 1e-30  # complex-step differentiation of M(q): exact to round-off, no cancellation


@kernel
def _unpack(theta):  # type: ignore[no-untyped-def]
    n = int(theta[0])
    k = HEADER
    parents = theta[k:k + n]
    k += n
    axes = theta[k:k + 3 * n].reshape((n, 3))
    k += 3 * n
    rot0 = theta[k:k + 9 * n].reshape((n, 3, 3))
    k += 9 * n
    origin = theta[k:k + 3 * n].reshape((n, 3))
    k += 3 * n
    bodies = theta[k:k + 10 * n].reshape((n, 10))
    k += 10 * n
    return n, parents, axes, rot0, origin, bodies, theta[k:k + n], theta[k + n:k + 2 * n]


@kernel
def _cross(a, b):  # type: ignore[no-untyped-def]
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@kernel
def _mv(r, v):  # type: ignore[no-untyped-def]
    """``r @ v`` for a 3x3 rotation (any dtype mix)."""
    return np.array([r[0, 0] * v[0] + r[0, 1] * v[1] + r[0, 2] * v[2],
                     r[1, 0] * v[0] + r[1, 1] * v[1] + r[1, 2] * v[2],
                     r[2, 0] * v[0] + r[2, 1] * v[1] + r[2, 2] * v[2]])


@kernel
def _mtv(r, v):  # type: ignore[no-untyped-def]
    """``r.T @ v``."""
    return np.array([r[0, 0] * v[0] + r[1, 0] * v[1] + r[2, 0] * v[2],
                     r[0, 1] * v[0] + r[1, 1] * v[1] + r[2, 1] * v[2],
                     r[0, 2] * v[0] + r[1, 2] * v[1] + r[2, 2] * v[2]])


@kernel
def _joint_rotation(rot0, axis, angle):  # type: ignore[no-untyped-def]
    """``rot0 @ Rot(axis, angle)`` (Rodrigues), in the dtype of ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    rj = np.array([[t * x * x + c, t * x * y - s * z, t * x * z + s * y],
                   [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
                   [t * x * z - s * y, t * y * z + s * x, t * z * z + c]])
    out = rj * 0.0
    for i in range(3):
        for j in range(3):
            out[i, j] = rot0[i, 0] * rj[0, j] + rot0[i, 1] * rj[1, j] + rot0[i, 2] * rj[2, j]
    return out


@kernel
def _inertia_times(b, w):  # type: ignore[no-untyped-def]
    """``I w`` for the inertia entries ``b[4:10]`` = (Ixx, Ixy, Iyy, Ixz, Iyz, Izz)."""
    return np.array([b[4] * w[0] + b[5] * w[1] + b[7] * w[2],
                     b[5] * w[0] + b[6] * w[1] + b[8] * w[2],
                     b[7] * w[0] + b[8] * w[1] + b[9] * w[2]])


@kernel
def _forward(theta, q, dq, ddq, with_gravity):  # type: ignore[no-untyped-def]
    """The forward pass: each frame's rotation in its parent, angular velocity, angular acceleration
    and linear acceleration of its origin (classical), in its own frame."""
    n, parents, axes, rot0, origin, _, _, _ = _unpack(theta)
    like = q[0] * 0.0 + dq[0] * 0.0 + ddq[0] * 0.0
    rots = np.zeros((n, 3, 3)) + like
    w = np.zeros((n, 3)) + like
    al = np.zeros((n, 3)) + like
    acc = np.zeros((n, 3)) + like
    base_acc = -theta[2:5] if with_gravity else np.zeros(3)
    for i in range(n):
        r = _joint_rotation(rot0[i], axes[i], q[i])
        rots[i] = r
        p = int(parents[i])
        spin = axes[i] * dq[i]
        if p < 0:
            w[i] = spin
            al[i] = axes[i] * ddq[i]
            acc[i] = _mtv(r, base_acc + np.zeros(3) * like)
        else:
            wp = _mtv(r, w[p])
            w[i] = wp + spin
            al[i] = _mtv(r, al[p]) + axes[i] * ddq[i] + _cross(wp, spin)
            acc[i] = _mtv(r, acc[p] + _cross(al[p], origin[i]) + _cross(w[p], _cross(w[p], origin[i])))
    return rots, w, al, acc


@kernel
def tree_rnea(theta, q, dq, ddq, with_gravity):  # type: ignore[no-untyped-def]
    """Inverse dynamics of the rigid bodies (recursive Newton-Euler), friction excluded."""
    n, parents, axes, _, origin, bodies, _, _ = _unpack(theta)
    rots, w, al, acc = _forward(theta, q, dq, ddq, with_gravity)
    force = w * 0.0
    moment = w * 0.0
    for i in range(n):
        b = bodies[i]
        h = b[1:4]
        force[i] = b[0] * acc[i] + _cross(al[i], h) + _cross(w[i], _cross(w[i], h))
        moment[i] = _inertia_times(b, al[i]) + _cross(w[i], _inertia_times(b, w[i])) + _cross(h, acc[i])
    tau = np.zeros(n) + (q[0] * 0.0 + dq[0] * 0.0 + ddq[0] * 0.0)
    for i in range(n - 1, -1, -1):
        tau[i] = axes[i, 0] * moment[i, 0] + axes[i, 1] * moment[i, 1] + axes[i, 2] * moment[i, 2]
        p = int(parents[i])
        if p >= 0:
            f_up = _mv(rots[i], force[i])
            force[p] += f_up
            moment[p] += _mv(rots[i], moment[i]) + _cross(origin[i], f_up)
    return tau


@kernel
def tree_inertia(theta, q):  # type: ignore[no-untyped-def]
    """M(q), column by column: the inverse dynamics of a unit acceleration at rest without gravity."""
    n = int(theta[0])
    m = np.zeros((n, n)) + q[0] * 0.0
    rest = np.zeros(n)
    for j in range(n):
        unit = np.zeros(n)
        unit[j] = 1.0
        m[:, j] = tree_rnea(theta, q, rest, unit, False)
    return m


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
    n, _, _, _, _, _, fv, fc = _unpack(theta)
    width = theta[1]
    out = np.zeros(n)
    for i in range(n):
        out[i] = fv[i] * dq[i] + (fc[i] * np.tanh(dq[i] / width) if width > 0.0 else fc[i] * np.sign(dq[i]))
    return out


@kernel
def tree_regressor(theta, q, dq, ddq):  # type: ignore[no-untyped-def]
    """``Y(q, dq, ddq)`` (n x 12 n): ten columns per body (m, m c, inertia about the joint-frame
    origin), then fv and fc per joint; ``Y @ phi = M ddq + C dq + G + F``."""
    n, parents, axes, _, origin, _, _, _ = _unpack(theta)
    rots, w, al, acc = _forward(theta, q, dq, ddq, True)
    y = np.zeros((n, 12 * n))
    for i in range(n):
        # the wrench of body i at its frame origin, linear in its ten parameters: rows force, moment
        blk = np.zeros((6, 10))
        a, wi, ali = acc[i], w[i], al[i]
        blk[0:3, 0] = a
        for col in range(3):
            unit = np.zeros(3)
            unit[col] = 1.0
            blk[0:3, 1 + col] = _cross(ali, unit) + _cross(wi, _cross(wi, unit))
            blk[3:6, 1 + col] = _cross(unit, a)
        for col in range(6):
            unit6 = np.zeros(10)
            unit6[4 + col] = 1.0
            blk[3:6, 4 + col] = _inertia_times(unit6, ali) + _cross(wi, _inertia_times(unit6, wi))
        # carried up to every ancestor joint, whose torque is the axis component of the moment
        j = i
        while j >= 0:
            for col in range(10):
                y[j, 10 * i + col] = axes[j, 0] * blk[3, col] + axes[j, 1] * blk[4, col] + axes[j, 2] * blk[5, col]
            p = int(parents[j])
            if p < 0:
                break
            up = np.zeros((6, 10))
            for col in range(10):
                f_up = _mv(rots[j], blk[0:3, col])
                up[0:3, col] = f_up
                up[3:6, col] = _mv(rots[j], blk[3:6, col]) + _cross(origin[j], f_up)
            blk = up
            j = p
    width = theta[1]
    for i in range(n):
        y[i, 10 * n + i] = dq[i]
        y[i, 11 * n + i] = np.tanh(dq[i] / width) if width > 0.0 else np.sign(dq[i])
    return y


@kernel
def tree_regressor_parameters(theta):  # type: ignore[no-untyped-def]
    n = int(theta[0])
    return theta[theta.shape[0] - 12 * n:].copy()


def pack_theta(parents: list[int], axes: FloatArray, rotations: FloatArray, origins: FloatArray, bodies: FloatArray,
               fv: FloatArray, fc: FloatArray, gravity: FloatArray, coulomb_width: float) -> FloatArray:
    """The flat ``theta`` of a tree (see the module docstring)."""
    n = len(parents)
    return np.concatenate(([float(n), float(coulomb_width)], np.asarray(gravity, float), np.asarray(parents, float),
                           np.asarray(axes, float).ravel(), np.asarray(rotations, float).ravel(),
                           np.asarray(origins, float).ravel(), np.asarray(bodies, float).ravel(),
                           np.asarray(fv, float), np.asarray(fc, float)))


def theta_names(joints: tuple[str, ...], bodies: tuple[str, ...]) -> tuple[str, ...]:
    names = ["n_joints", "coulomb_width", "gravity.x", "gravity.y", "gravity.z"]
    names += [f"{j}.parent" for j in joints]
    names += [f"{j}.axis_{c}" for j in joints for c in "xyz"]
    names += [f"{j}.R{r}{c}" for j in joints for r in range(3) for c in range(3)]
    names += [f"{j}.{c}" for j in joints for c in "xyz"]
    return (*names, *parameter_names(joints, bodies))


def parameter_names(joints: tuple[str, ...], bodies: tuple[str, ...]) -> tuple[str, ...]:
    return (*(f"{b}.{p}" for b in bodies for p in BODY_PARAMETERS), *(f"{j}.fv" for j in joints),
            *(f"{j}.fc" for j in joints))


def parameter_units(n: int) -> tuple[str, ...]:
    body = ("kg", "kg m", "kg m", "kg m", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2", "kg m^2")
    return (*(body * n), *(("N m s",) * n), *(("N m",) * n))
