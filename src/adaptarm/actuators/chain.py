"""The QArm actuator chain, stage by stage, in the thesis's order (section 2.2):

    controller torque -> Lambda (software-injected effectiveness) -> torque-to-PWM -> PWM saturation
    -> PWM rate limiter -> motor (duty x 12 V, current through R with back-EMF, torque Kt i per servo)

Each stage is a small object that can be switched off (``enabled=False``) and reports what it
clipped.  Stateful stages (the rate limiter) thread their state explicitly.  An :class:`Actuation`
turns the controller's torque into the quantity held between samples (``sample``) and that quantity
into joint torque inside the plant's integrator (``torque``, pure).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel
from .._validation import FloatArray, as_positive_scalar, as_vector
from ..errors import ParameterError
from .effectiveness import Effectiveness

# XM540-W270 figures (qarm.md [DX]); output side, gearbox included.
KT = 10.6 / 4.4  # N m / A (thesis 2.11)
RESISTANCE = 12.0 / 4.4  # ohm (thesis 2.12)
SUPPLY_VOLTAGE = 12.0  # V: duty 1 = 12 V
BACK_EMF = 12.0 / (30.0 * 2.0 * np.pi / 60.0)  # V s / rad (12 V at the 30 rev/min no-load speed)


# -- stage kernels (pure; the compiled engine calls the same functions) --------------------------


@kernel
def linear_duty(tau: FloatArray, scale: FloatArray, servos: FloatArray, kt: float, resistance: float, supply: float) -> FloatArray:
    """(2.10): ``duty = scale (tau / (servos Kt)) R / supply``."""
    return scale * tau * resistance / (servos * kt * supply)


@kernel
def saturate(u: FloatArray, limit: float) -> tuple[FloatArray, FloatArray]:
    """``clip(u, -limit, limit)`` and 1 where it clipped."""
    out = np.minimum(np.maximum(u, -limit), limit)
    return out, (out != u).astype(np.float64)


@kernel
def rate_limit(previous: FloatArray, u: FloatArray, step: float) -> tuple[FloatArray, FloatArray]:
    """Simulink Rate Limiter: ``clip(u, previous - step, previous + step)`` and 1 where it acted."""
    out = np.minimum(np.maximum(u, previous - step), previous + step)
    return out, (out != u).astype(np.float64)


@kernel
def motor_torque(duty: FloatArray, dq: FloatArray, servos: FloatArray, kt: float, resistance: float,
                 supply: float, ke: float) -> FloatArray:
    """``servos Kt (duty supply - Ke dq) / R``."""
    return servos * kt * (duty * supply - ke * dq) / resistance


# -- torque to PWM ------------------------------------------------------------------------------


class TorqueToPWM(ABC):
    """Maps joint torque [N m] to signed PWM duty (-1..1)."""

    name: str

    @abstractmethod
    def duty(self, tau: FloatArray) -> FloatArray: ...

    @abstractmethod
    def describe(self) -> dict[str, Any]: ...


class LinearTorqueToPWM(TorqueToPWM):
    """Thesis (2.10)-(2.12): ``V = (tau / (servos Kt)) R``, ``duty = V / 12 V`` (back-EMF and inductance neglected).

    ``servos`` per joint share the torque (the shoulder has two XM540s); ``scale`` multiplies the result
    per joint (Quanser's Simulink model scales the shoulder by 1.5 and the elbow by 0.5, unexplained).
    """

    name = "linear"

    def __init__(self, servos: ArrayLike, *, kt: float = KT, resistance: float = RESISTANCE,
                 supply: float = SUPPLY_VOLTAGE, scale: ArrayLike = 1.0) -> None:
        self.servos = as_vector("servos", servos)
        if np.any(self.servos < 1):
            raise ParameterError("servos", f"must be >= 1 per joint, got {self.servos.tolist()}")
        n = self.servos.shape[0]
        self.kt = as_positive_scalar("kt", kt)
        self.resistance = as_positive_scalar("resistance", resistance)
        self.supply = as_positive_scalar("supply", supply)
        self.scale = as_vector("scale", scale, n)

    def duty(self, tau: FloatArray) -> FloatArray:
        return linear_duty(tau, self.scale, self.servos, self.kt, self.resistance, self.supply)

    def describe(self) -> dict[str, Any]:
        return {"kind": "linear", "servos": self.servos.tolist(), "kt": self.kt, "resistance": self.resistance,
                "supply": self.supply, "scale": self.scale.tolist()}


class PolynomialTorqueToPWM(TorqueToPWM):
    """Current from a polynomial in |tau| per servo, ``i = c0 + c1 |tau| + c2 |tau|^2 + ...`` (sign kept),
    then ``duty = i R / 12 V``: the form of the thesis's fit to the XM540 torque-current curve (whose
    coefficients it does not print; supply your own)."""

    name = "polynomial"

    def __init__(self, coefficients: ArrayLike, servos: ArrayLike, *, resistance: float = RESISTANCE,
                 supply: float = SUPPLY_VOLTAGE) -> None:
        self.coefficients = as_vector("coefficients", coefficients)
        self.servos = as_vector("servos", servos)
        self.resistance = as_positive_scalar("resistance", resistance)
        self.supply = as_positive_scalar("supply", supply)

    def duty(self, tau: FloatArray) -> FloatArray:
        per_servo = np.abs(tau) / self.servos
        current = np.polynomial.polynomial.polyval(per_servo, self.coefficients)
        current = np.where(per_servo > 0, current, 0.0)
        return np.sign(tau) * current * self.resistance / self.supply

    def describe(self) -> dict[str, Any]:
        return {"kind": "polynomial", "coefficients": self.coefficients.tolist(), "servos": self.servos.tolist()}


class TableTorqueToPWM(TorqueToPWM):
    """A user table of (|torque|, duty) pairs, linearly interpolated, odd-symmetric, flat beyond the ends."""

    name = "table"

    def __init__(self, torque: ArrayLike, duty: ArrayLike) -> None:
        self.torque = as_vector("torque", torque)
        self.duty_values = as_vector("duty", duty, self.torque.shape[0])
        if self.torque.shape[0] < 2 or np.any(np.diff(self.torque) <= 0) or self.torque[0] < 0:
            raise ParameterError("torque", "must be >= 0 and strictly increasing, with at least 2 entries")

    def duty(self, tau: FloatArray) -> FloatArray:
        return np.sign(tau) * np.interp(np.abs(tau), self.torque, self.duty_values)

    def describe(self) -> dict[str, Any]:
        return {"kind": "table", "torque": self.torque.tolist(), "duty": self.duty_values.tolist()}


# -- limiting stages ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Saturation:
    """Clips the PWM duty to ``[-limit, limit]`` (thesis: 0.4)."""

    limit: float = 0.4
    enabled: bool = True

    def __post_init__(self) -> None:
        lim = as_positive_scalar("pwm_limit", self.limit)
        if lim > 1.0:
            raise ParameterError("pwm_limit", f"must be in (0, 1] (duty), got {lim}")

    def apply(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(clipped duty, 1 where it clipped)."""
        if not self.enabled:
            return u, np.zeros_like(u)
        return saturate(u, self.limit)


@dataclass(frozen=True)
class RateLimiter:
    """Simulink Rate Limiter semantics: ``y_k = clip(u_k, y_{k-1} - R h, y_{k-1} + R h)``.

    The limit acts on the previous *output*; ``initial`` is the output before the first sample
    (thesis: rising and falling rates 0.5 per second).
    """

    rate: float = 0.5
    initial: float = 0.0
    enabled: bool = True

    def __post_init__(self) -> None:
        as_positive_scalar("pwm_rate", self.rate)

    def init(self, n: int) -> FloatArray:
        return np.full(n, float(self.initial))

    def apply(self, previous: FloatArray, u: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        """(output, 1 where the rate limit acted); the output is also the next state."""
        if not self.enabled:
            return u.copy(), np.zeros_like(u)
        return rate_limit(previous, u, self.rate * h)


@dataclass(frozen=True)
class Motor:
    """Per joint: ``V = duty x supply``, ``i = (V - Ke w) / R``, ``tau = servos Kt i``.

    ``back_emf=False`` drops ``Ke w`` (the assumption behind (2.10)).  The reflected rotor inertia is a
    property of the plant model (``qarm_shoulder_elbow(rotor_inertia=True)``).
    """

    servos: tuple[float, ...]
    kt: float = KT
    resistance: float = RESISTANCE
    supply: float = SUPPLY_VOLTAGE
    ke: float = BACK_EMF
    back_emf: bool = True

    @property
    def effective_ke(self) -> float:
        return self.ke if self.back_emf else 0.0

    def torque(self, duty: FloatArray, dq: FloatArray) -> FloatArray:
        return motor_torque(duty, dq, np.asarray(self.servos, float), self.kt, self.resistance, self.supply, self.effective_ke)

    def describe(self) -> dict[str, Any]:
        return {"servos": list(self.servos), "kt": self.kt, "resistance": self.resistance, "supply": self.supply,
                "ke": self.ke if self.back_emf else 0.0}


# -- actuation: what the plant receives ---------------------------------------------------------


class Actuation(ABC):
    """Turns commanded torque into the held input (``sample``) and that into joint torque (``torque``)."""

    effectiveness: Effectiveness
    stage_names: tuple[str, ...] = ()

    @property
    def n_joints(self) -> int:
        return self.effectiveness.n_joints

    def init(self) -> FloatArray:
        return np.zeros(0)

    @abstractmethod
    def sample(self, state: FloatArray, t: float, tau: FloatArray, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(held input, next state, flags (len(stage_names), n): 1 where a stage clipped)."""

    @abstractmethod
    def torque(self, t: float, held: FloatArray, dq: FloatArray) -> FloatArray:
        """Joint torque delivered between samples (pure; called inside the integrator)."""

    @abstractmethod
    def describe(self) -> dict[str, Any]: ...


@dataclass
class IdealActuation(Actuation):
    """The thesis's simulation assumption: the plant receives ``Lambda(t) tau`` exactly."""

    effectiveness: Effectiveness
    stage_names: tuple[str, ...] = ()

    def sample(self, state, t, tau, h):  # type: ignore[override]
        return tau, state, np.zeros((0, tau.shape[0]))

    def torque(self, t, held, dq):  # type: ignore[override]
        return self.effectiveness.apply(t, held)

    def describe(self) -> dict[str, Any]:
        return {"kind": "ideal", "effectiveness": self.effectiveness.describe()}


@dataclass
class PWMActuation(Actuation):
    """The QArm chain: Lambda -> torque-to-PWM -> saturation -> rate limiter -> motor.

    Lambda is applied at the sample instant, as the thesis's Simulink model multiplies the commanded
    torque; the held input is the PWM duty.
    """

    effectiveness: Effectiveness
    conversion: TorqueToPWM
    saturation: Saturation = field(default_factory=Saturation)
    rate_limiter: RateLimiter = field(default_factory=RateLimiter)
    motor: Motor = field(default_factory=lambda: Motor(servos=(2.0, 1.0)))
    stage_names: tuple[str, ...] = ("saturation", "rate_limit")

    def init(self) -> FloatArray:
        return self.rate_limiter.init(self.n_joints)

    def sample(self, state, t, tau, h):  # type: ignore[override]
        duty = self.conversion.duty(self.effectiveness.apply(t, tau))
        duty, sat = self.saturation.apply(duty)
        duty, rate = self.rate_limiter.apply(state, duty, h)
        return duty, duty, np.vstack((sat, rate))

    def torque(self, t, held, dq):  # type: ignore[override]
        return self.motor.torque(held, dq)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "pwm", "effectiveness": self.effectiveness.describe(), "conversion": self.conversion.describe(),
            "pwm_limit": self.saturation.limit if self.saturation.enabled else None,
            "pwm_rate": self.rate_limiter.rate if self.rate_limiter.enabled else None,
            "motor": self.motor.describe(),
        }
