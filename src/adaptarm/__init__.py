"""adaptarm: adaptive control of robot manipulators with uncertain actuator effectiveness.

The package follows the thesis of Comeaux (2023): the model ``M(q) q'' + N(q, q') = Lambda tau`` with
an unknown diagonal ``Lambda = I + delta``, and three controllers: SAC (3.17)-(3.18), BAC
(3.31)-(3.33) and PAC (3.31), (3.32), (3.34).

Sub-packages: ``models``, ``laws`` (control laws), ``actuators``, ``trajectories``, ``simulation``,
``analysis``, ``scenarios``, ``verification``, ``reports``; ``cli`` is the command line.
"""

from ._kernel import kernel, with_into_form
from .actuators import ConstantEffectiveness, StepFault, TimeVaryingEffectiveness
from .errors import GainConditionWarning, ParameterError, SimulationDiverged
from .laws import BAC, PAC, PD, SAC, ComputedTorque, gain_condition_margin, projection
from .models import KernelModel, two_link_imi
from .simulation import SimulationOptions, SimulationResult, simulate
from .trajectories import CallableTrajectory, SmoothSine, thesis_ch4_trajectory

__version__ = "0.1.0"

__all__ = [
    "BAC", "PAC", "PD", "SAC", "CallableTrajectory", "ComputedTorque", "ConstantEffectiveness",
    "GainConditionWarning", "KernelModel", "ParameterError", "SimulationDiverged", "SimulationOptions",
    "SimulationResult", "SmoothSine", "StepFault", "TimeVaryingEffectiveness", "gain_condition_margin",
    "kernel", "projection", "simulate", "thesis_ch4_trajectory", "two_link_imi", "with_into_form",
]
