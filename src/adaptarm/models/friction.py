"""Joint friction: viscous, Coulomb and Stribeck, one joint at a time (the QArm's plant).

The equation is written once, for one joint (:func:`stribeck_joint`); the array form loops over it,
and the generated scalar plant kernels call it joint by joint.
"""

from __future__ import annotations

import numpy as np

from .._kernel import kernel
from .._validation import FloatArray

_SQRT_2E = float(np.sqrt(2.0 * np.e))
_SQRT_2 = float(np.sqrt(2.0))


@kernel
def stribeck_joint(bv: float, bc: float, width: float, bs: float, breakaway_velocity: float, w: float) -> float:
    """One joint's friction torque at speed ``w`` (the Stribeck form of MathWorks Simscape's Rotational
    Friction block; Armstrong-Helouvry, Dupont and Canudas de Wit, Automatica 30(7), 1994):

        tau_f = bv w + bc sgn(w) + sqrt(2 e) bs exp(-(w / w_st)^2) w / w_st,   w_st = sqrt(2) w_brk

    ``sgn`` is ``tanh(w / width)`` for ``width > 0``, else the sign.  The Stribeck term peaks at the
    breakaway velocity ``w_brk`` with exactly ``bs``: the breakaway torque is ``bc + bs`` there and
    falls to the Coulomb level as the joint speeds up (stick-slip when a controller holds the joint
    near rest).  ``bs = 0`` leaves the term out (the two-parameter friction of [SL], bit for bit)."""
    if width > 0.0:
        out = bv * w + bc * np.tanh(w / width)
    else:
        out = bv * w + bc * np.sign(w)
    if bs != 0.0:
        x = w / (_SQRT_2 * breakaway_velocity)
        out = out + _SQRT_2E * bs * np.exp(-x * x) * x
    return out


@kernel
def stribeck_friction(bv: FloatArray, bc: FloatArray, width: float, bs: FloatArray, breakaway_velocity: float,
                      dq: FloatArray) -> FloatArray:
    """:func:`stribeck_joint` for every joint."""
    out = np.empty(dq.shape[0])
    for i in range(dq.shape[0]):
        out[i] = stribeck_joint(bv[i], bc[i], width, bs[i], breakaway_velocity, dq[i])
    return out
