"""Control laws: pure kernels (:mod:`.kernels`) and the validated controller objects built on them."""

from .controllers import BAC, PAC, PD, SAC, AdaptiveController, ComputedTorque, Controller, Playback, gain_condition_margin
from .kernels import projection

__all__ = [
    "BAC", "PAC", "PD", "SAC", "AdaptiveController", "ComputedTorque", "Controller", "Playback",
    "gain_condition_margin", "projection",
]
