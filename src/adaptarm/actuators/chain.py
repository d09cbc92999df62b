"""The QArm actuator chain, stage by stage, in the thesis's order (section 2.2):

    controller torque -> Lambda (software-injected effectiveness) -> torque-to-PWM -> PWM saturation
    -> PWM rate limiter -> motor (duty x 12 V, current through R with back-EMF, torque Kt i per servo)

Each stage is a small object that can be switched off (``enabled=False``) and reports what it
clipped.  Stateful stages (the rate limiter) thread their state explicitly.  An :class:`Actuation`
turns the controller's torque into the quantity held between samples (``sample``) and that quantity
into joint torque inside the plant's integrator (``torque``, pure).

An actuation is a loop component (:mod:`adaptarm.simulation.sampled_loop`): it provides two kernels,
``sample_kernel(params, state, t, lam, tau, h) -> (held, state_next, outputs, flags)`` and
``torque_kernel(params, t, lam, held, dq) -> torque``, where ``lam`` is the diagonal of Lambda(t)
that the loop evaluates from the effectiveness, ``outputs`` the stage outputs named by
``output_names`` and ``flags`` the clip flags named by ``stage_names`` (one row per name).
``params`` is the actuation's :meth:`~Actuation.kernel_parameters`: a :class:`typing.NamedTuple`
declared beside each kind (:class:`PWMParameters`, :class:`BacklashPWMParameters`), whose fields the
kernels read by name; an extended kind holds its parent's parameters as one field.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel, with_into_form
from .._validation import FloatArray, as_positive_scalar, as_vector, reject_bool
from ..errors import ParameterError
from .effectiveness import Effectiveness

# XM540-W270 figures (qarm.md [DX]); output side, gearbox included.
KT = 10.6 / 4.4  # N m / A (thesis 2.11)
RESISTANCE = 12.0 / 4.4  # ohm (thesis 2.12)
SUPPLY_VOLTAGE = 12.0  # V: duty 1 = 12 V
BACK_EMF = 12.0 / (30.0 * 2.0 * np.pi / 60.0)  # V s / rad (12 V at the 30 rev/min no-load speed)
XM540_CURRENT_LIMIT = 2047 * 2.69e-3  # A: the XM540's Current Limit (address 38) default, 2047 units of 2.69 mA
RATED_TEMPERATURE = 25.0  # deg C: the winding temperature the datasheet's R, Kt and no-load speed hold at
COPPER_TEMPERATURE_COEFFICIENT = 0.00393  # 1/K: winding resistance R(T) = R (1 + a (T - 25))
MAGNET_TEMPERATURE_COEFFICIENT = -0.0012  # 1/K: NdFeB remanence, so Kt and Ke scale by (1 + b (T - 25))


# -- kernel parameters, one structure per kind (floats Python floats, arrays float64 C-contiguous) ---


class MotorParameters(NamedTuple):
    """:class:`Motor` as it acts (:meth:`Motor.kernel_parameters`): ``kt`` [N m/A], ``resistance``
    [ohm] (both at the winding temperature), ``supply`` [V], ``ke`` [V s/rad] (0 without back-EMF) and
    ``current_limit`` [A per servo] (inf: none)."""

    kt: float
    resistance: float
    supply: float
    ke: float
    current_limit: float


class LinearPWMParameters(NamedTuple):
    """:class:`LinearTorqueToPWM` (2.10): per-joint ``scale`` and ``servos``, and ``kt``, ``resistance``,
    ``supply``."""

    scale: FloatArray
    servos: FloatArray
    kt: float
    resistance: float
    supply: float


class PWMParameters(NamedTuple):
    """:class:`PWMActuation` (:func:`pwm_sample`, :func:`pwm_torque`): the torque-to-PWM law, the
    saturation's ``pwm_limit`` and the rate limiter's ``pwm_rate`` [1/s] (inf where the stage is off),
    the motor's servos per joint and the motor."""

    conversion: LinearPWMParameters
    pwm_limit: float
    pwm_rate: float
    motor_servos: FloatArray
    motor: MotorParameters


class GearParameters(NamedTuple):
    """:class:`BacklashPWMActuation`'s gear per joint: half its gap [rad], its contact stiffness
    [N m/rad] and damping [N m s/rad]."""

    half_gap: FloatArray
    stiffness: FloatArray
    damping: FloatArray


class BacklashPWMParameters(NamedTuple):
    """:class:`BacklashPWMActuation`: the PWM chain's parameters, its gear and the rotors' reflected
    inertia per joint [kg m^2]."""

    pwm: PWMParameters
    gear: GearParameters
    rotor_inertia: FloatArray


def _array(value: Any) -> FloatArray:
    return np.ascontiguousarray(value, dtype=np.float64)


# -- stage kernels (pure; the compiled engine calls the same functions) --------------------------


@kernel
def linear_duty(tau: FloatArray, scale: FloatArray, servos: FloatArray, kt: float, resistance: float, supply: float) -> FloatArray:
    """(2.10): ``duty = scale (tau / (servos Kt)) R / supply``."""
    return scale * tau * resistance / (servos * kt * supply)


@kernel
def clip_entry(u: float, lower: float, upper: float) -> tuple[float, float]:
    """``u`` clipped to ``[lower, upper]``, and 1.0 where that changed it (a NaN stays NaN, flagged)."""
    out = u
    if u > upper:
        out = upper
    elif u < lower:
        out = lower
    return out, 1.0 if out != u else 0.0


@kernel
def saturate_entry(u: float, limit: float) -> tuple[float, float]:
    """One duty of :func:`saturate`."""
    return clip_entry(u, -limit, limit)


@kernel
def rate_limit_entry(previous: float, u: float, step: float) -> tuple[float, float]:
    """One duty of :func:`rate_limit`."""
    return clip_entry(u, previous - step, previous + step)


@kernel
def saturate(u: FloatArray, limit: float) -> tuple[FloatArray, FloatArray]:
    """``clip(u, -limit, limit)`` and 1 where it clipped (:func:`saturate_entry`, joint by joint)."""
    out, acted = np.empty(u.shape[0]), np.empty(u.shape[0])
    for i in range(u.shape[0]):
        out[i], acted[i] = saturate_entry(u[i], limit)
    return out, acted


@kernel
def rate_limit(previous: FloatArray, u: FloatArray, step: float) -> tuple[FloatArray, FloatArray]:
    """Simulink Rate Limiter: ``clip(u, previous - step, previous + step)`` and 1 where it acted
    (:func:`rate_limit_entry`, joint by joint)."""
    out, acted = np.empty(u.shape[0]), np.empty(u.shape[0])
    for i in range(u.shape[0]):
        out[i], acted[i] = rate_limit_entry(previous[i], u[i], step)
    return out, acted


@kernel
def motor_current(duty: FloatArray, dq: FloatArray, resistance: float, supply: float, ke: float,
                  current_limit: float) -> FloatArray:
    """Current per servo: ``(duty supply - Ke dq) / R``, clipped to ``+-current_limit`` (inf: none)."""
    i = (duty * supply - ke * dq) / resistance
    return np.minimum(np.maximum(i, -current_limit), current_limit)


@kernel
def motor_torque(duty: FloatArray, dq: FloatArray, servos: FloatArray, kt: float, resistance: float,
                 supply: float, ke: float, current_limit: float) -> FloatArray:
    """``servos Kt i`` with the current of :func:`motor_current`."""
    return servos * kt * motor_current(duty, dq, resistance, supply, ke, current_limit)


@kernel
def ideal_sample_into(params, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray, h: float,
                      held: FloatArray, state_next: FloatArray, outputs: FloatArray, flags: FloatArray) -> None:
    """:func:`ideal_sample` into ``held`` (the other outputs are empty)."""
    for i in range(tau.shape[0]):
        held[i] = tau[i]


@with_into_form(ideal_sample_into)
@kernel
def ideal_sample(params, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray, h: float):
    """:class:`IdealActuation`: the commanded torque is held; no stages."""
    n = tau.shape[0]
    held = np.empty(n)
    ideal_sample_into(params, state, t, lam, tau, h, held, state, np.zeros((0, n)), np.zeros((0, n)))
    return held, state, np.zeros((0, n)), np.zeros((0, n))


@kernel
def ideal_torque_into(params, t: float, lam: FloatArray, held: FloatArray, dq: FloatArray, out: FloatArray) -> None:
    """:class:`IdealActuation` into ``out``: ``Lambda(t) tau``."""
    for i in range(out.shape[0]):
        out[i] = lam[i] * held[i]


@with_into_form(ideal_torque_into)
@kernel
def ideal_torque(params, t: float, lam: FloatArray, held: FloatArray, dq: FloatArray) -> FloatArray:
    """:func:`ideal_torque_into`, returned."""
    out = np.empty(held.shape[0])
    ideal_torque_into(params, t, lam, held, dq, out)
    return out


@kernel
def pwm_sample_into(params: PWMParameters, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray, h: float,
                    held: FloatArray, state_next: FloatArray, outputs: FloatArray, flags: FloatArray) -> None:
    """:func:`pwm_sample` into ``held``, ``state_next`` (not ``state`` itself), ``outputs`` (3, n) and
    ``flags`` (2, n): the same stage kernels, joint by joint with floats."""
    conv = params.conversion
    step = params.pwm_rate * h
    for i in range(tau.shape[0]):
        lam_tau = lam[i] * tau[i]
        duty = linear_duty(lam_tau, conv.scale[i], conv.servos[i], conv.kt, conv.resistance, conv.supply)
        saturated, flags[0, i] = saturate_entry(duty, params.pwm_limit)
        held[i], flags[1, i] = rate_limit_entry(state[i], saturated, step)
        state_next[i] = held[i]
        outputs[0, i] = lam_tau
        outputs[1, i] = duty
        outputs[2, i] = saturated


@with_into_form(pwm_sample_into)
@kernel
def pwm_sample(params: PWMParameters, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray, h: float):
    """:class:`PWMActuation` with the linear torque-to-PWM law: Lambda, (2.10), saturation, rate limiter.

    ``params`` a :class:`PWMParameters` (a stage switched off has an infinite limit or rate); state =
    the rate limiter's previous output.  Outputs: ``lambda_tau``, ``duty_command``,
    ``duty_saturated``; flags: saturation, rate limit.
    """
    n = tau.shape[0]
    held, state_next, outputs, flags = np.empty(n), np.empty(n), np.empty((3, n)), np.empty((2, n))
    pwm_sample_into(params, state, t, lam, tau, h, held, state_next, outputs, flags)
    return held, state_next, outputs, flags


@kernel
def pwm_torque(params: PWMParameters, t: float, lam: FloatArray, held: FloatArray, dq: FloatArray) -> FloatArray:
    """:class:`PWMActuation`: the motor's torque for the held duty (Lambda acted at the sample)."""
    motor = params.motor
    return motor_torque(held, dq, params.motor_servos, motor.kt, motor.resistance, motor.supply, motor.ke,
                        motor.current_limit)


@kernel
def pwm_torque_into(params: PWMParameters, t: float, lam: FloatArray, held: FloatArray, dq: FloatArray,
                    out: FloatArray) -> None:
    """:func:`pwm_torque` into ``out``: the same :func:`motor_torque`, called joint by joint with floats."""
    motor = params.motor
    for i in range(out.shape[0]):
        out[i] = motor_torque(held[i], dq[i], params.motor_servos[i], motor.kt, motor.resistance, motor.supply, motor.ke,
                              motor.current_limit)


with_into_form(pwm_torque_into)(pwm_torque)


@kernel
def backlash_sample_into(params: BacklashPWMParameters, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray,
                         h: float, held: FloatArray, state_next: FloatArray, outputs: FloatArray, flags: FloatArray) -> None:
    """:func:`backlash_sample` into the given arrays: :func:`pwm_sample_into` with the PWM chain's parameters."""
    pwm_sample_into(params.pwm, state, t, lam, tau, h, held, state_next, outputs, flags)


@with_into_form(backlash_sample_into)
@kernel
def backlash_sample(params: BacklashPWMParameters, state: FloatArray, t: float, lam: FloatArray, tau: FloatArray,
                    h: float):
    """:class:`BacklashPWMActuation`'s sample: :func:`pwm_sample` with its PWM chain's parameters."""
    return pwm_sample(params.pwm, state, t, lam, tau, h)


@kernel
def backlash_torque(params: BacklashPWMParameters, t: float, lam: FloatArray, held: FloatArray,
                    dq: FloatArray) -> FloatArray:
    """:func:`pwm_torque` with :class:`BacklashPWMActuation`'s PWM chain (the motor straight on the link;
    with drivetrain states the loop calls :func:`backlash_drive` instead)."""
    return pwm_torque(params.pwm, t, lam, held, dq)


@kernel
def backlash_drive(params: BacklashPWMParameters, t: float, lam: FloatArray, held: FloatArray, q: FloatArray,
                   dq: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:class:`BacklashPWMActuation`: the motor's rotor behind a gear with backlash, as drivetrain states.

    ``w = (theta_m, omega_m)``, the rotor's angle and speed in joint units; ``params`` a
    :class:`BacklashPWMParameters`: the PWM chain's (``params.pwm``), the gear's half gap, stiffness and
    damping per joint (``params.gear``) and the rotor's reflected inertia.  The rotor feels the motor's
    torque (back-EMF from its own speed) and the gear's; the link feels the gear's, which is zero inside
    the gap ``|theta_m - q| <= half gap`` and a stiff, damped, one-sided contact outside it (a dead zone:
    Nordin and Gutman, *Automatica* 38(10), 2002)."""
    motor, gear = params.pwm.motor, params.gear
    half_gap, stiffness, damping = gear.half_gap, gear.stiffness, gear.damping
    n = held.shape[0]
    theta_m, omega_m = w[:n], w[n:]
    tau_m = motor_torque(held, omega_m, params.pwm.motor_servos, motor.kt, motor.resistance, motor.supply, motor.ke,
                         motor.current_limit)
    tau_c = np.zeros(n)
    for i in range(n):
        gap = theta_m[i] - q[i]
        slip = omega_m[i] - dq[i]
        if gap > half_gap[i]:
            tau_c[i] = max(0.0, stiffness[i] * (gap - half_gap[i]) + damping[i] * slip)  # pushes, never pulls
        elif gap < -half_gap[i]:
            tau_c[i] = min(0.0, stiffness[i] * (gap + half_gap[i]) + damping[i] * slip)
    dw = np.empty(2 * n)
    dw[:n] = omega_m
    dw[n:] = (tau_m - tau_c) / params.rotor_inertia
    return tau_c, dw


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
        lim = as_positive_scalar("limit", self.limit)
        if lim > 1.0:
            raise ParameterError("limit", f"must be in (0, 1] (duty), got {lim}")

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
        as_positive_scalar("rate", self.rate)
        reject_bool("initial", self.initial)
        try:
            initial = float(self.initial)
        except (TypeError, ValueError):
            raise ParameterError("initial", f"expected a number, got {self.initial!r}") from None
        if not (np.isfinite(initial) and abs(initial) <= 1.0):
            raise ParameterError("initial", f"must be a finite duty in [-1, 1], got {self.initial!r}")

    def init(self, n: int) -> FloatArray:
        return np.full(n, float(self.initial))

    def apply(self, previous: FloatArray, u: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        """(output, 1 where the rate limit acted); the output is also the next state."""
        if not self.enabled:
            return u.copy(), np.zeros_like(u)
        return rate_limit(previous, u, self.rate * h)


@dataclass(frozen=True)
class Motor:
    """Per joint: ``V = duty x supply``, ``i = (V - Ke w) / R`` per servo, ``tau = servos Kt i``.

    ``back_emf=False`` drops ``Ke w`` (the assumption behind (2.10)).  The reflected rotor inertia is a
    property of the plant model (``qarm_shoulder_elbow(rotor_inertia=True)``).

    Hardware effects, off by default (``None``):

    * ``current_limit`` [A per servo] clips ``i`` (the XM540's Current Limit register defaults to
      :data:`XM540_CURRENT_LIMIT`, 5.5 A; in PWM mode a duty of 0.4 reaches it only while braking
      against the back-EMF);
    * ``temperature`` [deg C], the winding temperature: the datasheet's figures hold at 25 deg C;
      warmer, the winding resistance rises by 0.393 %/K (copper) and Kt and Ke fall by 0.12 %/K
      (NdFeB magnets), so the same duty gives less torque: a hot servo is derated.
    """

    servos: tuple[float, ...]
    kt: float = KT
    resistance: float = RESISTANCE
    supply: float = SUPPLY_VOLTAGE
    ke: float = BACK_EMF
    back_emf: bool = True
    current_limit: float | None = None
    temperature: float | None = None

    def __post_init__(self) -> None:
        servos = as_vector("servos", list(self.servos) if isinstance(self.servos, (list, tuple)) else self.servos)
        if np.any(servos < 1):
            raise ParameterError("servos", f"must be >= 1 per joint, got {servos.tolist()}")
        object.__setattr__(self, "servos", tuple(float(v) for v in servos))
        for name in ("kt", "resistance", "supply"):
            object.__setattr__(self, name, as_positive_scalar(name, getattr(self, name)))
        object.__setattr__(self, "ke", as_positive_scalar("ke", self.ke, allow_zero=True))
        if not isinstance(self.back_emf, bool):
            raise ParameterError("back_emf", f"expected true or false, got {self.back_emf!r}")
        if self.current_limit is not None:
            object.__setattr__(self, "current_limit", as_positive_scalar("current_limit", self.current_limit))
        if self.temperature is not None:
            reject_bool("temperature", self.temperature)
            try:
                temp = float(self.temperature)
            except (TypeError, ValueError):
                raise ParameterError("temperature", f"expected a number [deg C], got {self.temperature!r}") from None
            if not (np.isfinite(temp) and -40.0 <= temp <= 150.0):  # below that no XM540 runs; 150: class F insulation
                raise ParameterError("temperature", f"must be a winding temperature in [-40, 150] deg C, got {self.temperature!r}")
            object.__setattr__(self, "temperature", temp)

    def _thermal(self, coefficient: float) -> float:
        return 1.0 if self.temperature is None else 1.0 + coefficient * (self.temperature - RATED_TEMPERATURE)

    @property
    def hot_kt(self) -> float:
        """Kt at the winding temperature (``kt`` when ``temperature`` is None)."""
        return self.kt * self._thermal(MAGNET_TEMPERATURE_COEFFICIENT)  # x 1.0 exactly when off

    @property
    def hot_resistance(self) -> float:
        """R at the winding temperature (``resistance`` when ``temperature`` is None)."""
        return self.resistance * self._thermal(COPPER_TEMPERATURE_COEFFICIENT)

    @property
    def effective_ke(self) -> float:
        """Ke as the motor acts (0 without back-EMF; at the winding temperature)."""
        if not self.back_emf:
            return 0.0
        return self.ke * self._thermal(MAGNET_TEMPERATURE_COEFFICIENT)

    def kernel_parameters(self) -> MotorParameters:
        """Kt, R, supply, Ke and the current limit as the motor acts (inf: no limit)."""
        return MotorParameters(kt=float(self.hot_kt), resistance=float(self.hot_resistance), supply=float(self.supply),
                               ke=float(self.effective_ke),
                               current_limit=np.inf if self.current_limit is None else float(self.current_limit))

    def current(self, duty: FloatArray, dq: FloatArray) -> FloatArray:
        """Current per servo [A] (limited)."""
        p = self.kernel_parameters()
        return motor_current(np.asarray(duty, float), np.asarray(dq, float), p.resistance, p.supply, p.ke,
                             p.current_limit)

    def torque(self, duty: FloatArray, dq: FloatArray) -> FloatArray:
        p = self.kernel_parameters()
        return motor_torque(duty, dq, np.asarray(self.servos, float), p.kt, p.resistance, p.supply, p.ke,
                            p.current_limit)

    def describe(self) -> dict[str, Any]:
        return {"servos": list(self.servos), "kt": self.kt, "resistance": self.resistance, "supply": self.supply,
                "ke": self.ke if self.back_emf else 0.0, "current_limit": self.current_limit,
                "temperature": self.temperature}


# -- actuation: what the plant receives ---------------------------------------------------------


class Actuation(ABC):
    """Turns commanded torque into the held input (``sample``) and that into joint torque (``torque``).

    A kind with compiled kernels sets ``sample_kernel`` and ``torque_kernel`` (module level,
    ``@kernel``; signatures in the module docstring) and :meth:`kernel_parameters`; :meth:`sample`,
    :meth:`sample_stages` and :meth:`torque` then only call them, and the compiled engine calls the
    same functions.  A kind without kernels overrides :meth:`sample` and :meth:`torque` (or
    :meth:`sample_stages`, to record its stage outputs) and runs on the Python engine.
    """

    effectiveness: Effectiveness
    stage_names: tuple[str, ...] = ()  # clip flags, one row each
    output_names: tuple[str, ...] = ()  # stage outputs recorded per sample, one row each
    sample_kernel: Any = None
    torque_kernel: Any = None

    @property
    def n_joints(self) -> int:
        return self.effectiveness.n_joints

    def init(self) -> FloatArray:
        return np.zeros(0)

    def kernel_parameters(self) -> Any:
        """The values ``sample_kernel`` and ``torque_kernel`` take: the kind's NamedTuple (or a user
        kind's plain tuple), floats as Python floats and arrays float64 C-contiguous."""
        raise NotImplementedError(f"{type(self).__name__} has no kernel parameters")

    def _kernels(self) -> tuple[Any, Any]:
        if self.sample_kernel is None or self.torque_kernel is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither sample_kernel/torque_kernel nor "
                                      "sample()/torque()")
        return self.sample_kernel, self.torque_kernel

    def sample_stages(self, state: FloatArray, t: float, tau: FloatArray, h: float) -> tuple[FloatArray, ...]:
        """(held input, next state, stage outputs (len(output_names), n), flags (len(stage_names), n))."""
        fn = self._kernels()[0]
        return fn(self.kernel_parameters(), state, float(t), self.effectiveness.diagonal(t), tau, float(h))

    def sample(self, state: FloatArray, t: float, tau: FloatArray, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(held input, next state, flags (len(stage_names), n): 1 where a stage clipped)."""
        held, state, _outputs, flags = self.sample_stages(state, t, tau, h)
        return held, state, flags

    def torque(self, t: float, held: FloatArray, dq: FloatArray) -> FloatArray:
        """Joint torque delivered between samples (pure; called inside the integrator)."""
        fn = self._kernels()[1]
        return fn(self.kernel_parameters(), float(t), self.effectiveness.diagonal(t), held, dq)

    @abstractmethod
    def describe(self) -> dict[str, Any]: ...


@dataclass
class IdealActuation(Actuation):
    """The thesis's simulation assumption: the plant receives ``Lambda(t) tau`` exactly."""

    effectiveness: Effectiveness
    stage_names: tuple[str, ...] = ()
    sample_kernel = staticmethod(ideal_sample)
    torque_kernel = staticmethod(ideal_torque)

    def kernel_parameters(self) -> tuple[Any, ...]:
        return ()  # its kernels read nothing

    # the Python methods go through the effectiveness object (its own apply, if a user replaced it)
    def sample_stages(self, state, t, tau, h):  # type: ignore[override]
        n = np.shape(tau)[0]
        return np.array(tau, dtype=float), state, np.zeros((0, n)), np.zeros((0, n))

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
    output_names: tuple[str, ...] = ("lambda_tau", "duty_command", "duty_saturated")
    sample_kernel = staticmethod(pwm_sample)
    torque_kernel = staticmethod(pwm_torque)

    def __post_init__(self) -> None:
        for name, kind in (("effectiveness", Effectiveness), ("conversion", TorqueToPWM), ("saturation", Saturation),
                           ("rate_limiter", RateLimiter), ("motor", Motor)):
            if not isinstance(getattr(self, name), kind):
                raise ParameterError(name, f"expected a {kind.__name__}, got {type(getattr(self, name)).__name__}")
        n = self.effectiveness.n_joints
        servos = getattr(self.conversion, "servos", None)
        if servos is not None and len(servos) != n:
            raise ParameterError("conversion", f"has {len(servos)} joints, the effectiveness has {n}")
        if len(self.motor.servos) != n:
            raise ParameterError("motor", f"has {len(self.motor.servos)} joints, the effectiveness has {n}")

    def init(self) -> FloatArray:
        return self.rate_limiter.init(self.n_joints)

    def _without_kernel(self) -> str | None:
        """Which stage the kernels do not implement (a user stage, another torque-to-PWM law, or a stage
        method set on the instance), or None."""
        if type(self.conversion) is not LinearTorqueToPWM:
            return f"torque-to-PWM {type(self.conversion).__name__} has no compiled kernel (only the linear law)"
        for part, base in ((self.saturation, Saturation), (self.rate_limiter, RateLimiter), (self.motor, Motor)):
            if type(part) is not base:
                return f"actuator stage {type(part).__name__} has no compiled kernel"
        for part, methods in ((self.conversion, ("duty",)), (self.saturation, ("apply",)),
                              (self.rate_limiter, ("apply", "init")), (self.motor, ("torque",))):
            own = vars(part) if hasattr(part, "__dict__") else {}
            hit = next((m for m in methods if m in own), None)
            if hit:
                return f"actuator stage {type(part).__name__}.{hit} is set on the instance (no compiled kernel)"
        return None

    def kernel_parameters(self) -> PWMParameters:
        """The chain as :func:`pwm_sample` and :func:`pwm_torque` take it (linear torque-to-PWM only)."""
        cv, mo = self.conversion, self.motor
        reason = self._without_kernel()
        if reason:
            raise NotImplementedError(reason)
        conversion = LinearPWMParameters(scale=_array(cv.scale), servos=_array(cv.servos), kt=float(cv.kt),
                                         resistance=float(cv.resistance), supply=float(cv.supply))
        return PWMParameters(conversion=conversion,
                             pwm_limit=float(self.saturation.limit) if self.saturation.enabled else np.inf,
                             pwm_rate=float(self.rate_limiter.rate) if self.rate_limiter.enabled else np.inf,
                             motor_servos=_array(mo.servos), motor=mo.kernel_parameters())

    def sample_stages(self, state, t, tau, h):  # type: ignore[override]
        # the stage objects, in the order of pwm_sample (the compiled engine's kernel for the standard stages)
        lam_tau = self.effectiveness.apply(t, tau)
        command = self.conversion.duty(lam_tau)
        saturated, sat = self.saturation.apply(command)
        duty, rate = self.rate_limiter.apply(state, saturated, h)
        return duty, duty.copy(), np.vstack((lam_tau, command, saturated)), np.vstack((sat, rate))

    def torque(self, t, held, dq):  # type: ignore[override]
        return self.motor.torque(held, dq)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "pwm", "effectiveness": self.effectiveness.describe(), "conversion": self.conversion.describe(),
            "pwm_limit": self.saturation.limit if self.saturation.enabled else None,
            "pwm_rate": self.rate_limiter.rate if self.rate_limiter.enabled else None,
            "motor": self.motor.describe(),
        }


XM540_BACKLASH_DEG = 0.25  # the XM540-W270's gear backlash (ROBOTIS e-manual, specifications)


@dataclass
class BacklashPWMActuation(PWMActuation):
    """The QArm chain with each servo's rotor behind a gear with backlash (:func:`backlash_drive`).

    The rotor's reflected inertia moves from the plant's mass matrix into the drivetrain (give the plant
    without it).  ``backlash`` is the whole gap per joint [rad] (the XM540's 0.25 deg:
    :data:`XM540_BACKLASH_DEG`); ``stiffness`` [N m/rad] and ``damping`` [N m s/rad] are the gear's in
    contact (not published: defaults that make the contact stiff against the control loop's bandwidth
    and still integrable at the default sub-step).  The drivetrain states start at the joints' angle
    and speed, in the middle of the gap.
    """

    backlash: Any = None
    rotor_inertia: Any = None
    stiffness: float = 5000.0
    damping: float = 5.0
    sample_kernel = staticmethod(backlash_sample)
    torque_kernel = staticmethod(backlash_torque)
    drive_kernel = staticmethod(backlash_drive)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.n_joints
        self.backlash = as_vector("backlash", self.backlash, n)
        if np.any(self.backlash < 0) or np.any(self.backlash > np.radians(10.0)):
            raise ParameterError("backlash", f"must be in [0, 10 deg] per joint [rad], got {self.backlash.tolist()}")
        self.rotor_inertia = as_vector("rotor_inertia", self.rotor_inertia, n)
        if np.any(self.rotor_inertia <= 0):
            raise ParameterError("rotor_inertia", f"must be > 0 per joint [kg m^2] (the rotor is a state), got "
                                                  f"{self.rotor_inertia.tolist()}")
        self.stiffness = as_positive_scalar("stiffness", self.stiffness)
        self.damping = as_positive_scalar("damping", self.damping, allow_zero=True)

    def kernel_parameters(self) -> BacklashPWMParameters:
        n = self.n_joints
        gear = GearParameters(half_gap=_array(0.5 * self.backlash), stiffness=np.full(n, float(self.stiffness)),
                              damping=np.full(n, float(self.damping)))
        return BacklashPWMParameters(pwm=super().kernel_parameters(), gear=gear,
                                     rotor_inertia=_array(self.rotor_inertia))

    def drive_init(self, q0: FloatArray, dq0: FloatArray) -> FloatArray:
        return np.concatenate((np.asarray(q0, float), np.asarray(dq0, float)))

    def drive(self, t: float, held: FloatArray, q: FloatArray, dq: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(torque on the links, d(theta_m, omega_m)/dt)."""
        return backlash_drive(self.kernel_parameters(), float(t), self.effectiveness.diagonal(t), held, q, dq, w)

    def motor_speed(self, z: FloatArray) -> FloatArray:
        """The rotor's speed in a plant state ``(q, dq, theta_m, omega_m)``."""
        n = self.n_joints
        return np.asarray(z)[3 * n : 4 * n]

    def contact_frequency(self, min_link_inertia: float) -> float:
        """The gear contact's highest natural frequency [rad/s] with the given smallest link inertia."""
        return float(np.sqrt(self.stiffness * np.max(1.0 / self.rotor_inertia + 1.0 / min_link_inertia)))

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update(kind="pwm-backlash", backlash=self.backlash.tolist(), rotor_inertia=self.rotor_inertia.tolist(),
                   stiffness=self.stiffness, damping=self.damping)
        return out
