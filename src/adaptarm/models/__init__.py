"""Manipulator models: an immutable model object over pure, numba-compatible kernels."""

from .base import KernelModel, Manipulator, ModelKernels, forward_dynamics_kernel, inverse_dynamics_kernel
from .qarm import qarm, qarm_shoulder_elbow
from .two_link import TWO_LINK_KERNELS, two_link_imi

__all__ = [
    "KernelModel",
    "Manipulator",
    "ModelKernels",
    "TWO_LINK_KERNELS",
    "forward_dynamics_kernel",
    "inverse_dynamics_kernel",
    "qarm",
    "qarm_shoulder_elbow",
    "two_link_imi",
]
