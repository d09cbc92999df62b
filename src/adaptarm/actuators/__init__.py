"""Actuator stages; for now the control effectiveness Lambda = I + delta."""

from .effectiveness import ConstantEffectiveness, Effectiveness, StepFault, TimeVaryingEffectiveness

__all__ = ["ConstantEffectiveness", "Effectiveness", "StepFault", "TimeVaryingEffectiveness"]
