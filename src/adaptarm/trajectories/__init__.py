"""Desired joint trajectories with exact first and second derivatives."""

from .trajectories import CallableTrajectory, SmoothSine, Trajectory, smooth_sine_kernel, thesis_ch4_trajectory

__all__ = ["CallableTrajectory", "SmoothSine", "Trajectory", "smooth_sine_kernel", "thesis_ch4_trajectory"]
