"""A user law that reads a module constant: numba bakes it in when it compiles (used by
tests/test_engine_choice.py to check that the engine notices compiled code that is no longer the user's)."""

import numpy as np

import adaptarm as aa
from adaptarm.laws import kernels as K

GAIN = 1.0


@aa.kernel
def scaled_sac_law(params, x, e, de, yd):
    tau, dx = K.sac_law(params, x, e, de, yd)
    return GAIN * tau, dx


class ScaledSAC(aa.SAC):
    law_kernel = staticmethod(scaled_sac_law)


__all__ = ["GAIN", "ScaledSAC", "np"]
