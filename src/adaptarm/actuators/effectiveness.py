"""Control effectiveness Lambda(t) = I + delta(t) (diagonal), the thesis's model of actuator faults.

``delta_i = -0.75`` means joint ``i`` delivers 25 % of the commanded torque (75 % deficiency);
``delta_i = +0.4`` is a 40 % overdrive.  Lambda must stay positive definite (``delta > -1``); a dead
actuator (``delta = -1``) is accepted only with ``allow_dead=True``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel, with_into_form
from .._validation import FloatArray, as_positive_scalar, as_vector
from ..errors import ParameterError


def _check_delta(name: str, delta: FloatArray, allow_dead: bool) -> FloatArray:
    bad = delta < -1.0 if allow_dead else delta <= -1.0
    if np.any(bad):
        rel = ">= -1" if allow_dead else "> -1"
        raise ParameterError(name, f"entries must be {rel} so that Lambda = I + delta stays positive definite, got {delta.tolist()}")
    return delta


class ConstantEffectivenessParameters(NamedTuple):
    """:class:`ConstantEffectiveness`'s delta per joint."""

    delta: FloatArray


class StepFaultParameters(NamedTuple):
    """:class:`StepFault`: delta per joint before and from ``t_fault`` [s]."""

    before: FloatArray
    after: FloatArray
    t_fault: float


@kernel
def constant_delta_into(params: ConstantEffectivenessParameters, t: float, out: FloatArray) -> None:
    """delta(t) of :class:`ConstantEffectiveness` into ``out``: ``params.delta``."""
    for i in range(out.shape[0]):
        out[i] = params.delta[i]


@with_into_form(constant_delta_into)
@kernel
def constant_delta(params: ConstantEffectivenessParameters, t: float) -> FloatArray:
    """:func:`constant_delta_into`, returned."""
    out = np.empty(params.delta.shape[0])
    constant_delta_into(params, t, out)
    return out


@kernel
def step_delta_into(params: StepFaultParameters, t: float, out: FloatArray) -> None:
    """delta(t) of :class:`StepFault` into ``out``: ``params.after`` from ``params.t_fault``, ``params.before``
    until then."""
    values = params.after if t >= params.t_fault else params.before
    for i in range(out.shape[0]):
        out[i] = values[i]


@with_into_form(step_delta_into)
@kernel
def step_delta(params: StepFaultParameters, t: float) -> FloatArray:
    """:func:`step_delta_into`, returned."""
    out = np.empty(params.before.shape[0])
    step_delta_into(params, t, out)
    return out


class Effectiveness(ABC):
    """Diagonal control effectiveness; ``delta(t)`` returns the diagonal of delta at time t.

    A kind with a compiled kernel sets ``delta_kernel(params, t) -> delta`` (module level, ``@kernel``)
    and :meth:`kernel_parameters` (a :class:`typing.NamedTuple` its kernel reads by name, or a plain
    tuple; floats as Python floats, arrays float64 C-contiguous); ``delta`` then only calls it, and the
    compiled engine calls the same function.  A kind without one overrides :meth:`delta` (Python engine
    only).
    """

    n_joints: int
    allow_dead: bool = False
    delta_kernel: Any = None

    def kernel_parameters(self) -> Any:
        """The values ``delta_kernel`` takes."""
        raise NotImplementedError(f"{type(self).__name__} has no kernel parameters")

    def delta(self, t: float) -> FloatArray:
        if self.delta_kernel is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither delta_kernel nor delta()")
        return self.delta_kernel(self.kernel_parameters(), float(t))

    def delta_many(self, t: FloatArray) -> FloatArray:
        """``delta`` on a grid, shape ``(len(t), n)``."""
        return np.array([self.delta(float(tk)) for tk in t]).reshape(len(t), self.n_joints)

    def diagonal(self, t: float) -> FloatArray:
        """Diagonal of Lambda(t) = I + delta(t)."""
        return 1.0 + self.delta(t)

    def apply(self, t: float, tau: FloatArray) -> FloatArray:
        """Torque delivered by the actuators for the commanded ``tau``."""
        return self.diagonal(t) * tau

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times where delta jumps (adaptive solvers restart there)."""
        return ()

    @abstractmethod
    def describe(self) -> dict[str, Any]: ...


class ConstantEffectiveness(Effectiveness):
    """Constant delta per joint.

    Examples
    --------
    >>> ConstantEffectiveness([-0.75, -0.75]).diagonal(0.0).tolist()
    [0.25, 0.25]
    """

    delta_kernel = staticmethod(constant_delta)

    def __init__(self, delta: ArrayLike, *, allow_dead: bool = False) -> None:
        d = as_vector("delta", delta)
        self.allow_dead = allow_dead
        self._delta = _check_delta("delta", d, allow_dead)
        self.n_joints = d.shape[0]

    def kernel_parameters(self) -> ConstantEffectivenessParameters:
        return ConstantEffectivenessParameters(delta=np.ascontiguousarray(self._delta, dtype=np.float64))

    def describe(self) -> dict[str, Any]:
        return {"kind": "constant", "delta": self._delta.tolist()}


class StepFault(Effectiveness):
    """delta jumps from ``before`` to ``after`` at ``t_fault`` (a sudden actuator fault)."""

    delta_kernel = staticmethod(step_delta)

    def __init__(self, before: ArrayLike, after: ArrayLike, t_fault: float, *, allow_dead: bool = False) -> None:
        b = as_vector("before", before)
        a = as_vector("after", after, b.shape[0])
        self.allow_dead = allow_dead
        self._before = _check_delta("before", b, allow_dead)
        self._after = _check_delta("after", a, allow_dead)
        self.t_fault = as_positive_scalar("t_fault", t_fault, allow_zero=True)
        self.n_joints = b.shape[0]

    @property
    def before(self) -> FloatArray:
        return self._before.copy()

    @property
    def after(self) -> FloatArray:
        return self._after.copy()

    def kernel_parameters(self) -> StepFaultParameters:
        return StepFaultParameters(before=np.ascontiguousarray(self._before, dtype=np.float64),
                                   after=np.ascontiguousarray(self._after, dtype=np.float64),
                                   t_fault=float(self.t_fault))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.t_fault,)

    def describe(self) -> dict[str, Any]:
        return {"kind": "step", "before": self._before.tolist(), "after": self._after.tolist(), "t_fault": self.t_fault}


class TimeVaryingEffectiveness(Effectiveness):
    """delta given by a function of time, checked at every evaluation."""

    def __init__(self, function: Callable[[float], ArrayLike], n_joints: int, *, allow_dead: bool = False) -> None:
        if not callable(function):
            raise ParameterError("function", "must be callable as function(t) -> delta")
        self._function = function
        self.n_joints = int(n_joints)
        self.allow_dead = allow_dead
        self.delta(0.0)  # fail early on a bad function

    def delta(self, t: float) -> FloatArray:
        d = as_vector(f"delta(t={t:.6g})", self._function(t), self.n_joints)
        return _check_delta(f"delta(t={t:.6g})", d, self.allow_dead)

    def describe(self) -> dict[str, Any]:
        return {"kind": "time-varying", "function": getattr(self._function, "__name__", repr(self._function))}
