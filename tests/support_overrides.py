"""User components that set a kernel of their own *and* override another method of the same role
(used by tests/test_component_overrides.py): the override must not be replaced by an inherited kernel."""

import numpy as np

import adaptarm as aa
from adaptarm.actuators import chain as CH
from adaptarm.actuators.effectiveness import constant_delta
from adaptarm.laws import kernels as K


@aa.kernel
def own_sac_law(params, x, e, de, yd):
    return K.sac_law(params, x, e, de, yd)


class BoxedSAC(aa.SAC):
    """Its own law kernel, and an ``advance`` (no kernel) that keeps phi_hat in a box."""

    name = "boxed-sac"
    law_kernel = staticmethod(own_sac_law)
    box = 0.05

    def advance(self, x, dx, h):
        x_next, hits = super().advance(x, dx, h)
        return np.clip(x_next, -self.box, self.box), hits


@aa.kernel
def own_ideal_sample(params, state, t, lam, tau, h):
    return CH.ideal_sample(params, state, t, lam, tau, h)


class FaultAfter(CH.IdealActuation):
    """Its own sample kernel, and a ``torque`` (no kernel) that loses joint 2 after 0.1 s."""

    sample_kernel = staticmethod(own_ideal_sample)

    def torque(self, t, held, dq):
        out = np.array(super().torque(t, held, dq))
        if t >= 0.1:
            out[1] = 0.0
        return out


@aa.kernel
def own_constant_delta(params, t):
    return constant_delta(params, t)


class Degrading(aa.ConstantEffectiveness):
    """Its own delta kernel, and a ``diagonal`` that halves joint 2 after 0.1 s (the compiled loop only
    knows 1 + delta)."""

    delta_kernel = staticmethod(own_constant_delta)

    def diagonal(self, t):
        lam = np.array(super().diagonal(t))
        if t >= 0.1:
            lam[1] *= 0.5
        return lam
