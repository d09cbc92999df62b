"""User components with compiled kernels (used by tests/test_engine_choice.py and
tests/test_loop_components.py): a trajectory, an effectiveness and an actuation written the way the
README describes, importable by name."""

import numpy as np

import adaptarm as aa
from adaptarm.actuators.chain import Actuation
from adaptarm.actuators.effectiveness import Effectiveness
from adaptarm.trajectories.trajectories import Trajectory


@aa.kernel
def chirp_kernel(params, t):
    """qd = a sin(w t + k t^2 / 2) with its exact derivatives."""
    a, w, k = params
    phase = w * t + 0.5 * k * t * t
    rate = w + k * t
    return a * np.sin(phase), a * rate * np.cos(phase), a * (k * np.cos(phase) - rate * rate * np.sin(phase))


class Chirp(Trajectory):
    trajectory_kernel = staticmethod(chirp_kernel)

    def __init__(self, amplitude, omega, sweep):
        self.a = np.asarray(amplitude, dtype=float)
        self.w = np.broadcast_to(np.asarray(omega, dtype=float), self.a.shape).copy()
        self.k = np.broadcast_to(np.asarray(sweep, dtype=float), self.a.shape).copy()
        self.n_joints = self.a.shape[0]

    def kernel_parameters(self):
        return (self.a, self.w, self.k)

    def describe(self):
        return {"kind": "chirp"}


SCALE = 1.0  # a module constant numba bakes in: the tests change it to make compiled code stale


@aa.kernel
def fading_delta(params, t):
    """delta drifting from d0 to d1 with time constant tc (times SCALE)."""
    d0, d1, tc = params
    return SCALE * (d1 + (d0 - d1) * np.exp(-t / tc))


class Fading(Effectiveness):
    delta_kernel = staticmethod(fading_delta)

    def __init__(self, d0, d1, tc):
        self.d0, self.d1, self.tc = np.asarray(d0, float), np.asarray(d1, float), float(tc)
        self.n_joints = self.d0.shape[0]

    def kernel_parameters(self):
        return (self.d0, self.d1, self.tc)

    def describe(self):
        return {"kind": "fading"}


@aa.kernel
def dropout_sample(params, state, t, lam, tau, h):
    """Holds Lambda tau, with joint 1 cut between t_off and t_on; records what it cut."""
    t_off, t_on = params
    n = tau.shape[0]
    outputs = np.empty((1, n))
    outputs[0] = lam * tau
    held = outputs[0].copy()
    flags = np.zeros((1, n))
    if t_off <= t < t_on:
        held[0] = 0.0
        flags[0, 0] = 1.0
    return held, state, outputs, flags


@aa.kernel
def dropout_torque(params, t, lam, held, dq):
    return held.copy()


class KernelDropout(Actuation):
    """A user actuation with kernels: joint 1 delivers nothing between t_off and t_on."""

    stage_names = ("dropout",)
    output_names = ("lambda_tau",)
    sample_kernel = staticmethod(dropout_sample)
    torque_kernel = staticmethod(dropout_torque)

    def __init__(self, effectiveness, t_off=0.3, t_on=0.6):
        self.effectiveness, self.t_off, self.t_on = effectiveness, float(t_off), float(t_on)

    def kernel_parameters(self):
        return (self.t_off, self.t_on)

    def describe(self):
        return {"kind": "kernel-dropout", "t_off": self.t_off, "t_on": self.t_on}


@aa.kernel
def allocating_delta_into(params, t, out):
    """An into-form that breaks its contract: it allocates (the compiled plant half cannot take it)."""
    out[:] = np.full(out.shape[0], params[0])


@aa.with_into_form(allocating_delta_into)
@aa.kernel
def allocating_delta(params, t):
    return np.full(2, params[0])


class AllocatingInto(Effectiveness):
    """A constant delta whose declared into-form allocates."""

    delta_kernel = staticmethod(allocating_delta)

    def __init__(self, delta):
        self.value = float(delta)
        self.n_joints = 2

    def kernel_parameters(self):
        return (self.value,)

    def describe(self):
        return {"kind": "allocating-into"}
