"""Closed-loop simulation: sampled-data (default) and continuous modes."""

from .integrators import rk4_step
from .options import SimulationOptions
from .result import SimulationResult
from .simulator import simulate

__all__ = ["SimulationOptions", "SimulationResult", "rk4_step", "simulate"]
