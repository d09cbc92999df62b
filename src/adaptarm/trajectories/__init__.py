"""Desired joint trajectories with exact first and second derivatives."""

from .trajectories import (
    CallableTrajectory,
    SampledTrajectory,
    SmoothSine,
    SoftStart,
    Trajectory,
    smooth_sine_kernel,
    soft_start_reference,
    thesis_ch4_trajectory,
)

__all__ = ["CallableTrajectory", "SampledTrajectory", "SmoothSine", "SoftStart", "Trajectory", "smooth_sine_kernel",
           "soft_start_reference", "thesis_ch4_trajectory"]
