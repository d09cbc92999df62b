"""Quanser QArm: the 4-joint model and the shoulder/elbow model of the thesis, from first principles.

The rigid-body kernels are generated from the sympy derivation in
:mod:`adaptarm.models.qarm_derivation` (file ``_qarm_generated.py``) and cross-checked against
Pinocchio in the tests.  Joint angles are the hardware's ``phi`` (home = 0); the DH angles of the
derivation are ``theta = phi + [0, beta - pi/2, -beta, 0]`` and are formed inside the kernels.

Figures (``../shared/reference/qarm.md``): geometry [UM, PY], masses, COM distances and inertias [DP],
friction ``tau_f = Bv dphi + Bc sign(dphi)`` [SL].  ``friction_width > 0`` replaces ``sign`` by
``tanh(dphi / friction_width)`` (smooth, for simulation).  ``bs*`` > 0 adds a Stribeck peak, so the
torque at breakaway is ``Bc + bs`` (see :func:`adaptarm.models.friction.stribeck_joint`; zero by default).
``jr*`` are reflected rotor inertias added
to the diagonal of M (zero unless the motor fidelity layer is on).  The wrist inertia I4A is 6.528e-4
[DP] (5.528e-4 in [SL]); only the 4-joint model uses it.
"""

from __future__ import annotations

import math

import numpy as np

from .._kernel import kernel, with_into_form
from .._validation import FloatArray
from ..errors import ParameterError
from . import _qarm_generated as gen
from .base import KernelModel, ModelKernels
from .friction import stribeck_friction  # noqa: F401 - the QArm's friction, also importable from here
from .qarm_parameters import PARAM_NAMES_4, PHI_NAMES_2, PHI_NAMES_4

L1, L2, L3, L4, L5 = 0.14, 0.35, 0.05, 0.25, 0.15

RIGID_BODY_VALUES: dict[str, float] = {
    "m1": 0.7906, "m2": 0.4591, "m3": 0.269, "m4": 0.257,
    "lc1": 0.0399, "lc2": 0.1071, "lc3": 0.1561, "lc4": 0.0998,
    "I1A": 1.489e-3, "I2A": 1.922e-4, "I2L": 9.610e-3, "I3A": 2.679e-4, "I3L": 2.069e-3,
    "I4A": 6.528e-4, "I4L": 1.120e-3, "m_L": 0.0,
    "lambda1": L1, "lambda2": math.hypot(L2, L3), "lambda3": L4 + L5, "g": 9.81,
}
BETA = math.atan2(L3, L2)
FRICTION_VISCOUS = (0.2119, 0.0457, 0.001, 0.008)  # base, shoulder, elbow, wrist [N m s/rad]
FRICTION_COULOMB = (0.0838, 0.6701, 0.6156, 0.0275)  # [N m]
ROTOR_INERTIA = (0.28, 0.56, 0.14, 0.0)  # reflected rotor inertia [SL] [kg m^2]; wrist not given

EXTRA_NAMES_4 = ("beta", "bv1", "bv2", "bv3", "bv4", "bc1", "bc2", "bc3", "bc4", "friction_width", "jr1", "jr2", "jr3", "jr4",
                 "bs1", "bs2", "bs3", "bs4", "breakaway_velocity")
EXTRA_NAMES_2 = ("beta", "bv2", "bv3", "bc2", "bc3", "friction_width", "jr2", "jr3", "bs2", "bs3", "breakaway_velocity")
BREAKAWAY_VELOCITY = 0.1  # [rad/s]: Simscape's Rotational Friction default; used only where a bs* is set
THETA_NAMES_4 = PARAM_NAMES_4 + EXTRA_NAMES_4
THETA_NAMES_2 = PARAM_NAMES_4 + EXTRA_NAMES_2
_P = len(PARAM_NAMES_4)


def _units(names: tuple[str, ...]) -> tuple[str, ...]:
    """Units of regressor parameters: masses ``m*`` in kg, inertias ``I*`` in kg m^2."""
    return tuple("kg" if name.startswith("m") else "kg m^2" for name in names)


PHI_UNITS_2 = _units(PHI_NAMES_2)
PHI_UNITS_4 = _units(PHI_NAMES_4)
_PHI2_INDEX = np.array([PARAM_NAMES_4.index(k) for k in PHI_NAMES_2])
_PHI4_INDEX = np.array([PARAM_NAMES_4.index(k) for k in PHI_NAMES_4])


# -- shoulder/elbow model: q = [phi2, phi3] --------------------------------------------------


@kernel
def _dh2(theta: FloatArray, q: FloatArray) -> FloatArray:
    beta = theta[_P]
    th = np.empty(2)
    th[0] = q[0] + beta - 0.5 * np.pi
    th[1] = q[1] - beta
    return th


@kernel
def qarm2_inertia_into(theta: FloatArray, q: FloatArray, out: FloatArray) -> None:
    """``M(q)`` into ``out``: the rigid body's (generated, in the hardware's angles) plus the reflected rotor
    inertias on the diagonal."""
    gen.qarm2_inertia_into(theta, q, out)
    out[0, 0] += theta[_P + 6]
    out[1, 1] += theta[_P + 7]


@with_into_form(qarm2_inertia_into)
@kernel
def qarm2_inertia(theta: FloatArray, q: FloatArray) -> FloatArray:
    m = np.empty((2, 2))
    qarm2_inertia_into(theta, q, m)
    return m


@kernel
def qarm2_coriolis(theta: FloatArray, q: FloatArray, dq: FloatArray) -> FloatArray:
    return gen.qarm2_coriolis(theta, _dh2(theta, q), dq)


@kernel
def qarm2_gravity(theta: FloatArray, q: FloatArray) -> FloatArray:
    return gen.qarm2_gravity(theta, _dh2(theta, q))


@kernel
def qarm2_friction(theta: FloatArray, dq: FloatArray) -> FloatArray:
    return stribeck_friction(theta[_P + 1 : _P + 3], theta[_P + 3 : _P + 5], theta[_P + 5], theta[_P + 8 : _P + 10],
                             theta[_P + 10], dq)


@with_into_form(gen.qarm2_regressor_into)
@kernel
def qarm2_regressor(theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
    """The regressor in the hardware's angles: ``gen.qarm2_regressor_into`` (the derivation's expression with
    the DH offsets substituted; the tests hold it to ``gen.qarm2_regressor`` at ``_dh2(theta, q)``), returned."""
    y = np.empty((2, 6))
    gen.qarm2_regressor_into(theta, q, dq, ddq, y)
    return y


@kernel
def qarm2_regressor_as_printed(theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
    """The thesis's regressor (3.7)-(3.11) exactly as printed, with the base angle theta1 = 0.

    As printed it writes cos(theta1) and sin(theta1 + theta3) where theta2 and theta2 + theta3 are
    meant, the m4 column uses (lambda2 + lambda3 - lambda_c4)^2 and drops terms; see the README.
    """
    lc2, lc3, lc4 = theta[5], theta[6], theta[7]
    l2, l3, g = theta[17], theta[18], theta[19]
    th = _dh2(theta, q)
    t2, t3 = th[0], th[1]
    d2, d3 = dq[0], dq[1]
    dd2, dd3 = ddq[0], ddq[1]
    s3, c3 = np.sin(t3), np.cos(t3)
    c1, s13 = 1.0, np.sin(t3)  # theta1 = 0: cos(theta1) = 1, sin(theta1 + theta3) = sin(theta3)
    a = (dd2 * (l2**2 + lc3**2 - 2 * l2 * lc3 * s3) + dd3 * (lc3**2 - lc3 * l2 * s3) - 2 * d2 * d3 * l2 * lc3 * c3
         - d3**2 * lc3 * l2 * c3 - g * (l2 * c1 - lc3 * s13))
    b = dd2 * lc3**2 - dd2 * l2 * lc3 * s3 + dd3 * lc3**2 + d2**2 * lc3 * l2 * c3 + g * lc3 * s13
    c = (dd2 * (l2 + l3 - lc4) ** 2 + dd3 * (l3 - lc4 - l2 * s3) * (l3 - lc4) - d3**2 * l2 * c3 * (l3 - lc4)
         - g * (l2 * c1 - (l3 - lc4) * s13))
    d = dd2 * (-l2 * s3 + l3 - lc4) * (l3 - lc4) + dd3 * (l3 - lc4) ** 2 + g * (l3 - lc4) * s13
    y = np.zeros((2, 6))
    y[0, 0] = dd2 * (l2 - lc2) ** 2 - g * (l2 - lc2) * np.cos(t2)
    y[0, 1] = dd2
    y[0, 2] = a
    y[1, 2] = b
    y[0, 3] = dd2 + dd3
    y[1, 3] = dd2 + dd3
    y[0, 4] = c
    y[1, 4] = d
    y[0, 5] = dd2 + dd3
    y[1, 5] = dd2 + dd3
    return y


@kernel
def qarm2_parameters(theta: FloatArray) -> FloatArray:
    return theta[_PHI2_INDEX]


# -- 4-joint model: q = [phi1, phi2, phi3, phi4] ---------------------------------------------


@kernel
def _dh4(theta: FloatArray, q: FloatArray) -> FloatArray:
    beta = theta[_P]
    th = q.copy()
    th[1] = q[1] + beta - 0.5 * np.pi
    th[2] = q[2] - beta
    return th


@kernel
def qarm4_inertia_into(theta: FloatArray, q: FloatArray, out: FloatArray) -> None:
    """``M(q)`` into ``out`` (see :func:`qarm2_inertia_into`)."""
    gen.qarm4_inertia_into(theta, q, out)
    for i in range(4):
        out[i, i] += theta[_P + 10 + i]


@with_into_form(qarm4_inertia_into)
@kernel
def qarm4_inertia(theta: FloatArray, q: FloatArray) -> FloatArray:
    m = np.empty((4, 4))
    qarm4_inertia_into(theta, q, m)
    return m


@kernel
def qarm4_coriolis(theta: FloatArray, q: FloatArray, dq: FloatArray) -> FloatArray:
    return gen.qarm4_coriolis(theta, _dh4(theta, q), dq)


@kernel
def qarm4_gravity(theta: FloatArray, q: FloatArray) -> FloatArray:
    return gen.qarm4_gravity(theta, _dh4(theta, q))


@kernel
def qarm4_friction(theta: FloatArray, dq: FloatArray) -> FloatArray:
    return stribeck_friction(theta[_P + 1 : _P + 5], theta[_P + 5 : _P + 9], theta[_P + 9], theta[_P + 14 : _P + 18],
                             theta[_P + 18], dq)


@with_into_form(gen.qarm4_regressor_into)
@kernel
def qarm4_regressor(theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
    """The regressor in the hardware's angles: ``gen.qarm4_regressor_into`` (the derivation's expression with
    the DH offsets substituted; the tests hold it to ``gen.qarm4_regressor`` at ``_dh4(theta, q)``), returned."""
    y = np.empty((4, 11))
    gen.qarm4_regressor_into(theta, q, dq, ddq, y)
    return y


@kernel
def qarm4_parameters(theta: FloatArray) -> FloatArray:
    return theta[_PHI4_INDEX]


# the plant's accelerations: scalar code generated from the derivation (the array kernels above, solved,
# are the reference the tests hold it to)
QARM2_KERNELS = ModelKernels(qarm2_inertia, qarm2_coriolis, qarm2_gravity, qarm2_friction, qarm2_regressor, qarm2_parameters,
                             forward_dynamics_into=gen.qarm2_forward_dynamics_into)
QARM2_PRINTED_KERNELS = QARM2_KERNELS._replace(regressor=qarm2_regressor_as_printed)
QARM4_KERNELS = ModelKernels(qarm4_inertia, qarm4_coriolis, qarm4_gravity, qarm4_friction, qarm4_regressor, qarm4_parameters,
                             forward_dynamics_into=gen.qarm4_forward_dynamics_into)

# The regressors cover the rigid body only: they are exact when these entries are zero.
REGRESSOR_EXCLUDES_2 = ("m_L", "bv2", "bv3", "bc2", "bc3", "jr2", "jr3", "bs2", "bs3")
REGRESSOR_EXCLUDES_4 = ("bv1", "bv2", "bv3", "bv4", "bc1", "bc2", "bc3", "bc4", "jr1", "jr2", "jr3", "jr4", "bs1", "bs2", "bs3",
                        "bs4")


def _theta(names: tuple[str, ...], values: dict[str, float], overrides: dict[str, float]) -> np.ndarray:
    for key in overrides:
        if key not in names:
            raise ParameterError(key, f"unknown QArm parameter; valid names: {', '.join(names)}")
    merged = {**values, **overrides}
    for key, value in overrides.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ParameterError(key, f"expected a number, got {value!r}")
    theta = np.array([float(merged[k]) for k in names])
    for k, v in zip(names, theta, strict=True):
        if not np.isfinite(v):
            raise ParameterError(k, f"must be finite, got {v}")
        if v < 0 and k != "beta":
            raise ParameterError(k, f"must be >= 0, got {v}")
        if k == "breakaway_velocity" and v <= 0:
            raise ParameterError(k, f"must be > 0 [rad/s], got {v}")
    return theta


def qarm_shoulder_elbow(
    *, friction: bool = True, rotor_inertia: bool = False, regressor: str = "derived", **overrides: float
) -> KernelModel:
    """The thesis's shoulder/elbow model (base and wrist held still), joints ``[phi2, phi3]``.

    Parameters
    ----------
    friction : identified viscous + Coulomb friction on (True) or off.
    rotor_inertia : add the reflected rotor inertias (0.56, 0.14 kg m^2) to M.
    regressor : ``"derived"`` (exact for phi = [m2, I2L, m3, I3L, m4, I4L]) or ``"as_printed"``
        (the thesis's (3.7)-(3.11), to reproduce it; not exact).
    overrides : any entry of ``THETA_NAMES_2`` (``m_L`` for a point load, ``friction_width`` > 0 for
        smooth friction, ...).

    Examples
    --------
    >>> arm = qarm_shoulder_elbow(friction=False)
    >>> arm.inertia([0.0, 0.0]).round(5).tolist()
    [[0.14806, 0.03886], [0.03886, 0.0329]]
    >>> arm.gravity([0.0, 0.0]).round(3).tolist()
    [-1.584, -1.169]
    """
    if regressor not in ("derived", "as_printed"):
        raise ParameterError("regressor", f"must be 'derived' or 'as_printed', got {regressor!r}")
    values = dict(RIGID_BODY_VALUES, beta=BETA, friction_width=0.0, bs2=0.0, bs3=0.0,
                  breakaway_velocity=BREAKAWAY_VELOCITY)
    values.update(bv2=FRICTION_VISCOUS[1], bv3=FRICTION_VISCOUS[2], bc2=FRICTION_COULOMB[1], bc3=FRICTION_COULOMB[2])
    if not friction:
        values.update(bv2=0.0, bv3=0.0, bc2=0.0, bc3=0.0)
    values.update(jr2=ROTOR_INERTIA[1] if rotor_inertia else 0.0, jr3=ROTOR_INERTIA[2] if rotor_inertia else 0.0)
    return KernelModel(
        name="qarm-shoulder-elbow" + ("-printed-regressor" if regressor == "as_printed" else ""),
        n_joints=2,
        theta_names=THETA_NAMES_2,
        theta=_theta(THETA_NAMES_2, values, overrides),
        parameter_names=PHI_NAMES_2,
        kernels=QARM2_PRINTED_KERNELS if regressor == "as_printed" else QARM2_KERNELS,
        regressor_excludes=REGRESSOR_EXCLUDES_2,
        parameter_units=PHI_UNITS_2,
    )


def qarm(*, friction: bool = True, rotor_inertia: bool = False, **overrides: float) -> KernelModel:
    """The 4-joint QArm, joints ``[phi1 (base), phi2 (shoulder), phi3 (elbow), phi4 (wrist)]``.

    The regressor is for phi = [I1A, m2, I2A, I2L, m3, I3A, I3L, m4, I4A, I4L, m_L] (lengths known).
    """
    values = dict(RIGID_BODY_VALUES, beta=BETA, friction_width=0.0, breakaway_velocity=BREAKAWAY_VELOCITY)
    for i in range(4):
        values[f"bs{i + 1}"] = 0.0
        values[f"bv{i + 1}"] = FRICTION_VISCOUS[i] if friction else 0.0
        values[f"bc{i + 1}"] = FRICTION_COULOMB[i] if friction else 0.0
        values[f"jr{i + 1}"] = ROTOR_INERTIA[i] if rotor_inertia else 0.0
    return KernelModel(
        name="qarm",
        n_joints=4,
        theta_names=THETA_NAMES_4,
        theta=_theta(THETA_NAMES_4, values, overrides),
        parameter_names=PHI_NAMES_4,
        kernels=QARM4_KERNELS,
        regressor_excludes=REGRESSOR_EXCLUDES_4,
        parameter_units=PHI_UNITS_4,
    )
