"""The manipulator-model protocol and a base class that implements it from pure kernels.

A model is immutable and holds no work state (Pinocchio's split between ``Model`` and the
algorithms).  Its numerical content lives in :class:`ModelKernels`: plain functions of floats and
arrays, written in the subset of Python that numba's nopython mode compiles, so a compiled engine
can call the very same code.  The object methods below only bind the model's parameter vector.

Conventions, for an ``n``-joint arm with ``p`` regressor parameters::

    M(q) ddq + C(q, dq) dq + G(q) + F(dq) = tau_applied
    Y(q, dq, ddq) @ phi = M(q) ddq + C(q, dq) dq + G(q) + F(dq)

``C`` is built from the Christoffel symbols of ``M``, so ``dM/dt - 2 C`` is skew-symmetric.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel
from .._validation import FloatArray, as_vector
from ..errors import ParameterError


class ModelKernels(NamedTuple):
    """Pure functions describing a model; ``theta`` is the model's physical parameter vector.

    ``regressor(theta, q, dq, ddq)`` receives ``theta`` too, for models whose regressor depends on
    known constants (link lengths, say); its columns are multiplied by the regressor parameters phi.
    """

    inertia: Callable[[FloatArray, FloatArray], FloatArray]
    coriolis: Callable[[FloatArray, FloatArray, FloatArray], FloatArray]
    gravity: Callable[[FloatArray, FloatArray], FloatArray]
    friction: Callable[[FloatArray, FloatArray], FloatArray]
    regressor: Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]
    regressor_parameters: Callable[[FloatArray], FloatArray]
    # optional: ``bias(theta, q, dq) = C(q, dq) dq + G(q) + F(dq)``, what the simulated plant needs,
    # for a model that computes it more cheaply than its C matrix (a tree model: one Newton-Euler pass)
    bias: Callable[[FloatArray, FloatArray, FloatArray], FloatArray] | None = None
    # optional: ``forward_dynamics(theta, q, dq, tau) = ddq`` by an algorithm of its own (a tree model:
    # the articulated-body algorithm), which ``KernelModel.forward_dynamics`` then uses instead of
    # solving with M: verify's forward/inverse check compares two independent algorithms
    forward_dynamics: Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray] | None = None
    # optional: ``forward_dynamics_into(theta, q, dq, tau, out)`` writes ``M^-1 (tau - C dq - G - F)`` into
    # ``out`` and allocates nothing: what the simulated plant calls four times per RK4 step (generated
    # as scalar code for the models whose equations are symbolic); without it the plant solves with
    # ``inertia`` and ``bias``
    forward_dynamics_into: Callable[[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray], None] | None = None


@runtime_checkable
class Manipulator(Protocol):
    """What every manipulator model provides."""

    name: str
    n_joints: int
    parameter_names: tuple[str, ...]

    @property
    def parameters(self) -> FloatArray: ...
    def inertia(self, q: ArrayLike) -> FloatArray: ...
    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> FloatArray: ...
    def gravity(self, q: ArrayLike) -> FloatArray: ...
    def friction(self, dq: ArrayLike) -> FloatArray: ...
    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> FloatArray: ...
    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray: ...
    def regressor(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray: ...


@kernel
def spd_solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """``x`` with ``a x = b`` for a symmetric positive-definite ``a``, by Cholesky factorisation.

    Written out rather than calling LAPACK: for the few-joint inertia matrices of a manipulator the
    call's fixed cost dominates compiled code.  A matrix that is not positive definite gives NaN, which
    the simulator reports as divergence.
    """
    n = b.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return np.full(n, np.nan)
        low[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    x = np.empty(n)
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]
    return x


def forward_dynamics_kernel(
    kernels: ModelKernels, theta: FloatArray, q: FloatArray, dq: FloatArray, tau: FloatArray
) -> FloatArray:
    """ddq = M(q)^-1 (tau - C(q, dq) dq - G(q) - F(dq)), by the model's own ``forward_dynamics``
    kernel where it has one."""
    if kernels.forward_dynamics is not None:
        return kernels.forward_dynamics(theta, q, dq, tau)
    m = kernels.inertia(theta, q)
    rhs = tau - kernels.coriolis(theta, q, dq) @ dq - kernels.gravity(theta, q) - kernels.friction(theta, dq)
    return np.linalg.solve(m, rhs)


def inverse_dynamics_kernel(
    kernels: ModelKernels, theta: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray
) -> FloatArray:
    """tau = M(q) ddq + C(q, dq) dq + G(q) + F(dq)."""
    return (
        kernels.inertia(theta, q) @ ddq
        + kernels.coriolis(theta, q, dq) @ dq
        + kernels.gravity(theta, q)
        + kernels.friction(theta, dq)
    )


@dataclass(frozen=True, eq=False)
class KernelModel:
    """A manipulator model defined by its :class:`ModelKernels` and physical parameters ``theta``.

    Subclasses fill in ``kernels``, names and defaults; the instance is immutable.
    """

    name: str
    n_joints: int
    theta_names: tuple[str, ...]
    theta: FloatArray
    parameter_names: tuple[str, ...]
    kernels: ModelKernels = field(repr=False)
    # theta entries that the regressor does not cover (friction, load, rotor inertia): the identity
    # Y phi = M ddq + C dq + G + F is exact when they are zero (see ``rigid_body``).
    regressor_excludes: tuple[str, ...] = ()
    # units of the regressor parameters, one per entry of ``parameter_names`` ("kg", "kg m^2",
    # "N m s"); empty when unknown, and figures then show no unit
    parameter_units: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        theta = as_vector("theta", self.theta, len(self.theta_names))
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)
        units = tuple(str(u) for u in self.parameter_units)
        if units and len(units) != len(self.parameter_names):
            raise ParameterError(
                "parameter_units", f"needs one unit per parameter ({len(self.parameter_names)}), got {len(units)}"
            )
        object.__setattr__(self, "parameter_units", units)

    # -- parameters -------------------------------------------------------------------------
    @property
    def parameters(self) -> FloatArray:
        """The true regressor parameter vector phi (names in ``parameter_names``)."""
        return np.asarray(self.kernels.regressor_parameters(self.theta), dtype=float)

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    def parameter_unit_dict(self) -> dict[str, str]:
        """The units of the regressor parameters by name (empty when unknown)."""
        return dict(zip(self.parameter_names, self.parameter_units, strict=False)) if self.parameter_units else {}

    def parameter_dict(self) -> dict[str, float]:
        """The true regressor parameters by name."""
        return dict(zip(self.parameter_names, self.parameters.tolist(), strict=True))

    def theta_dict(self) -> dict[str, float]:
        """The physical parameters by name."""
        return dict(zip(self.theta_names, self.theta.tolist(), strict=True))

    # -- dynamics ---------------------------------------------------------------------------
    def _q(self, name: str, value: ArrayLike) -> FloatArray:
        return as_vector(name, value, self.n_joints)

    def inertia(self, q: ArrayLike) -> FloatArray:
        """Joint-space inertia matrix M(q), symmetric positive definite."""
        return self.kernels.inertia(self.theta, self._q("q", q))

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """Christoffel-consistent Coriolis/centripetal matrix C(q, dq)."""
        return self.kernels.coriolis(self.theta, self._q("q", q), self._q("dq", dq))

    def gravity(self, q: ArrayLike) -> FloatArray:
        """Gravity torque vector G(q)."""
        return self.kernels.gravity(self.theta, self._q("q", q))

    def friction(self, dq: ArrayLike) -> FloatArray:
        """Friction torque vector F(dq)."""
        return self.kernels.friction(self.theta, self._q("dq", dq))

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> FloatArray:
        """Joint accelerations produced by the applied torque ``tau``."""
        return forward_dynamics_kernel(
            self.kernels, self.theta, self._q("q", q), self._q("dq", dq), self._q("tau", tau)
        )

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray:
        """Torque needed for the accelerations ``ddq``."""
        return inverse_dynamics_kernel(
            self.kernels, self.theta, self._q("q", q), self._q("dq", dq), self._q("ddq", ddq)
        )

    def regressor(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> FloatArray:
        """Regressor Y(q, dq, ddq) (n x p), with Y @ parameters = inverse_dynamics."""
        return self.kernels.regressor(self.theta, self._q("q", q), self._q("dq", dq), self._q("ddq", ddq))

    def rigid_body(self) -> KernelModel:
        """A copy with the entries the regressor does not cover set to zero (``regressor_excludes``)."""
        return self.with_theta(**{k: 0.0 for k in self.regressor_excludes}) if self.regressor_excludes else self

    def with_theta(self, **changes: float) -> KernelModel:
        """A copy with some physical parameters changed (unknown names are rejected)."""
        values = self.theta_dict()
        for key, value in changes.items():
            if key not in values:
                raise ParameterError(key, f"unknown parameter; valid names: {', '.join(self.theta_names)}")
            values[key] = float(value)
        return replace(self, theta=np.array(list(values.values())))
