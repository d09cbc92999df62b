"""Two-link planar arm of thesis chapter 4 (the IMI direct-drive model of its reference [46]).

Horizontal plane (no gravity), viscous friction.  The inertia matrix is the thesis's; the Coriolis
matrix and the five-parameter regressor are derived in :func:`adaptarm.models.symbolic.two_link_imi`
(run ``python -m adaptarm.models.symbolic`` to print them) and the tests compare these kernels with
that derivation at random points.

Parameters (``theta`` = regressor parameters ``phi``)::

    p1 = 3.473 kg m^2, p2 = 0.193 kg m^2 (as printed in the thesis), p3 = 0.242 kg m^2,
    fd1 = 5.3 N m s, fd2 = 1.1 N m s

The IMI arm is usually quoted with p2 = 0.196 kg m^2; the thesis prints 0.193.  The default follows
the thesis; pass ``p2=0.196`` for the literature value.
"""

from __future__ import annotations

import numpy as np

from .._kernel import kernel, with_into_form
from .._validation import FloatArray, as_positive_scalar
from ..errors import ParameterError
from ._two_link_generated import two_link_forward_dynamics_into
from .base import KernelModel, ModelKernels

THETA_NAMES = ("p1", "p2", "p3", "fd1", "fd2")
THETA_UNITS = ("kg m^2", "kg m^2", "kg m^2", "N m s", "N m s")
THESIS_VALUES = {"p1": 3.473, "p2": 0.193, "p3": 0.242, "fd1": 5.3, "fd2": 1.1}


@kernel
def two_link_inertia_into(theta: FloatArray, q: FloatArray, m: FloatArray) -> None:
    """``M(q)`` into ``m``."""
    c2 = np.cos(q[1])
    m[0, 0] = theta[0] + 2.0 * theta[2] * c2
    m[0, 1] = theta[1] + theta[2] * c2
    m[1, 0] = m[0, 1]
    m[1, 1] = theta[1]


@with_into_form(two_link_inertia_into)
@kernel
def two_link_inertia(theta: FloatArray, q: FloatArray) -> FloatArray:
    m = np.empty((2, 2))
    two_link_inertia_into(theta, q, m)
    return m


@kernel
def two_link_coriolis(theta: FloatArray, q: FloatArray, dq: FloatArray) -> FloatArray:
    h = theta[2] * np.sin(q[1])
    c = np.empty((2, 2))
    c[0, 0] = -h * dq[1]
    c[0, 1] = -h * (dq[0] + dq[1])
    c[1, 0] = h * dq[0]
    c[1, 1] = 0.0
    return c


@kernel
def two_link_gravity(theta: FloatArray, q: FloatArray) -> FloatArray:
    return np.zeros(2)


@kernel
def two_link_friction(theta: FloatArray, dq: FloatArray) -> FloatArray:
    f = np.empty(2)
    f[0] = theta[3] * dq[0]
    f[1] = theta[4] * dq[1]
    return f


@kernel
def two_link_regressor_into(theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray, y: FloatArray) -> None:
    """The regressor ``Y(q, dq, ddq)`` (2 x 5, ``phi = [p1, p2, p3, fd1, fd2]``) into ``y``."""
    s2 = np.sin(q[1])
    c2 = np.cos(q[1])
    y[0, 0] = ddq[0]
    y[0, 1] = ddq[1]
    y[0, 2] = c2 * (2.0 * ddq[0] + ddq[1]) - s2 * dq[1] * (2.0 * dq[0] + dq[1])
    y[0, 3] = dq[0]
    y[0, 4] = 0.0
    y[1, 0] = 0.0
    y[1, 1] = ddq[0] + ddq[1]
    y[1, 2] = c2 * ddq[0] + s2 * dq[0] * dq[0]
    y[1, 3] = 0.0
    y[1, 4] = dq[1]


@with_into_form(two_link_regressor_into)
@kernel
def two_link_regressor(theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
    """:func:`two_link_regressor_into`, returned."""
    y = np.empty((2, 5))
    two_link_regressor_into(theta, q, dq, ddq, y)
    return y


@kernel
def two_link_parameters(theta: FloatArray) -> FloatArray:
    return theta.copy()


TWO_LINK_KERNELS = ModelKernels(
    inertia=two_link_inertia,
    coriolis=two_link_coriolis,
    gravity=two_link_gravity,
    friction=two_link_friction,
    regressor=two_link_regressor,
    regressor_parameters=two_link_parameters,
    forward_dynamics_into=two_link_forward_dynamics_into,  # the plant's accelerations, scalar code
)


def two_link_imi(
    p1: float = THESIS_VALUES["p1"],
    p2: float = THESIS_VALUES["p2"],
    p3: float = THESIS_VALUES["p3"],
    fd1: float = THESIS_VALUES["fd1"],
    fd2: float = THESIS_VALUES["fd2"],
) -> KernelModel:
    """The chapter 4 two-link arm.

    Parameters
    ----------
    p1, p2, p3 : float
        Inertia parameters in kg m^2 (> 0, with p1 p2 - p2^2 - p3^2 > 0 so that M is positive definite).
    fd1, fd2 : float
        Viscous friction coefficients in N m s (>= 0).

    Examples
    --------
    >>> arm = two_link_imi()
    >>> arm.inertia([0.0, 0.0]).round(3).tolist()
    [[3.957, 0.435], [0.435, 0.193]]
    >>> arm.parameter_names
    ('p1', 'p2', 'p3', 'fd1', 'fd2')
    >>> arm.parameter_units
    ('kg m^2', 'kg m^2', 'kg m^2', 'N m s', 'N m s')
    """
    values = {
        "p1": as_positive_scalar("p1", p1),
        "p2": as_positive_scalar("p2", p2),
        "p3": as_positive_scalar("p3", p3),
        "fd1": as_positive_scalar("fd1", fd1, allow_zero=True),
        "fd2": as_positive_scalar("fd2", fd2, allow_zero=True),
    }
    # det M(q) = p1 p2 - p2^2 - p3^2 cos^2 q2 >= p1 p2 - p2^2 - p3^2 must be positive.
    if values["p1"] * values["p2"] - values["p2"] ** 2 - values["p3"] ** 2 <= 0.0:
        raise ParameterError("p3", "too large: M(q) must be positive definite (p1 p2 - p2^2 - p3^2 > 0)")
    return KernelModel(
        name="two-link-imi",
        n_joints=2,
        theta_names=THETA_NAMES,
        theta=np.array([values[k] for k in THETA_NAMES]),
        parameter_names=THETA_NAMES,
        kernels=TWO_LINK_KERNELS,
        parameter_units=THETA_UNITS,
    )
