"""Actuator stages: control effectiveness Lambda = I + delta and the QArm PWM chain."""

from .chain import (
    Actuation,
    BacklashPWMActuation,
    IdealActuation,
    LinearTorqueToPWM,
    Motor,
    PolynomialTorqueToPWM,
    PWMActuation,
    RateLimiter,
    Saturation,
    TableTorqueToPWM,
    TorqueToPWM,
)
from .effectiveness import ConstantEffectiveness, Effectiveness, StepFault, TimeVaryingEffectiveness

__all__ = [
    "Actuation", "BacklashPWMActuation", "ConstantEffectiveness", "Effectiveness", "IdealActuation", "LinearTorqueToPWM", "Motor",
    "PWMActuation", "PolynomialTorqueToPWM", "RateLimiter", "Saturation", "StepFault", "TableTorqueToPWM",
    "TimeVaryingEffectiveness", "TorqueToPWM",
]
