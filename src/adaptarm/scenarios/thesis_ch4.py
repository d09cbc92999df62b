"""Scenario ``thesis-ch4``: the chapter 4 simulation study (two-link arm, 75 % deficiency).

Settings printed in the thesis: q(0) = [0.5, 0.5] rad at rest, trajectory (4.1), Kr = diag(0.55, 0.6),
mu = 1.5 I, rho = 0.35, kn = 0.5, Gamma = 0.55 I5, gamma = 25 I2, delta = -0.75, bounds
[-0.77, -0.5] for both BAC and PAC.

Settings the thesis does not state, and our choices (all overridable with ``--set``):

- ``t_final = 40`` s.  The error integrals have settled by then (BAC's int e1^2 changes by 0.2 %
  from 30 to 40 s, PAC's is flat after 10 s; see the final-time table of the report).
- ``phi_hat0 = "true"``: the estimator starts from the nominal (true) parameters; with zeros the
  errors are several times larger than Table 4.1 (report, sensitivity table).
- ``delta_hat0`` = midpoint of the bounds, -0.635: the only neutral interior choice (BAC needs a
  strictly interior start).
- ``epsilon = 0.01``: boundary layer of the projection, 4 % of the bound interval.
- sampled-data at 1 kHz with one RK4 plant step per sample (``mode="continuous"`` for the theory's
  setting); ``engine="auto"`` runs the compiled loop when numba is installed (same kernels, same
  numbers to round-off; the first run of a process pays ~15 s of compilation).
- PD/CT baselines (not in the thesis): ``kp = 15``, ``kd = 10`` (the same error filter, mu = 1.5).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..actuators.effectiveness import ConstantEffectiveness, Effectiveness, StepFault
from ..errors import ParameterError
from ..laws.controllers import BAC, PAC, PD, SAC, ComputedTorque, Controller
from ..models.two_link import THESIS_VALUES, two_link_imi
from ..simulation.options import SimulationOptions, SolverMethod
from ..trajectories.trajectories import SmoothSine
from .base import Scenario, Setup, per_joint, perturbed_plant, simulation_options

Vector = float | list[float]


class ThesisCh4Settings(BaseModel):
    """Every setting of the chapter 4 study (names as used by ``--set``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # simulation
    t_final: float = Field(40.0, gt=0, description="final time [s]")
    mode: Literal["sampled", "continuous"] = "sampled"
    rate_hz: float = Field(1000.0, gt=0, description="controller rate [Hz]")
    substeps: int = Field(1, ge=1, description="RK4 plant steps per sample")
    method: SolverMethod = "RK45"
    rtol: float = Field(1e-8, gt=0, lt=1)
    atol: float = Field(1e-10, gt=0, lt=1)
    record_dt: float | None = Field(None, gt=0, description="recording interval, continuous mode [s]")
    state_bound: float = Field(1e4, gt=0)
    engine: Literal["python", "compiled", "auto"] = "auto"
    # plant
    p1: float = THESIS_VALUES["p1"]
    p2: float = THESIS_VALUES["p2"]
    p3: float = THESIS_VALUES["p3"]
    fd1: float = THESIS_VALUES["fd1"]
    fd2: float = THESIS_VALUES["fd2"]
    plant_error: dict[str, float] | None = Field(
        None, description="relative error of the plant's p1..fd2 against the controller's model, e.g. {\"p1\": 0.1}")
    q0: list[float] = [0.5, 0.5]
    dq0: list[float] = [0.0, 0.0]
    delta: Vector = -0.75
    delta_after: Vector | None = Field(None, description="delta after a step fault at t_fault (None: no fault)")
    t_fault: float | None = Field(None, ge=0, description="time of the step fault [s] (with delta_after)")
    # trajectory (4.1)
    amplitude: list[float] = [0.7, 1.2]
    omega: Vector = 1.0
    c: Vector = 0.3
    # adaptive controllers
    kr: Vector = [0.55, 0.6]
    mu: Vector = 1.5
    kn: float = 0.5
    rho: float = 0.35
    zeta: list[float] | None = None
    gamma_phi: Vector = 0.55
    gamma_delta: Vector = 25.0
    delta_min: Vector = -0.77
    delta_max: Vector = -0.5
    delta_hat0: Vector | None = None
    phi_hat0: Literal["true", "zero"] | list[float] = "true"
    epsilon: float = 0.01
    update_sign: Literal["proof", "as_printed"] = "proof"
    strict: bool = False
    # baselines
    kp: Vector = 15.0
    kd: Vector = 10.0

    def simulation_options(self) -> SimulationOptions:
        return simulation_options(
            t_final=self.t_final, mode=self.mode, rate_hz=self.rate_hz, substeps=self.substeps,
            method=self.method, rtol=self.rtol, atol=self.atol, record_dt=self.record_dt,
            state_bound=self.state_bound, engine=self.engine,
        )


class ThesisCh4(Scenario):
    name = "thesis-ch4"
    description = "Chapter 4: two-link arm, 75 % actuator deficiency, SAC vs BAC vs PAC"
    settings_model = ThesisCh4Settings
    controllers = ("sac", "bac", "pac", "pd", "ct")

    def uncertain_parameters(self) -> tuple[str, ...]:
        return ("p1", "p2", "p3", "fd1", "fd2")

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, ThesisCh4Settings) else ThesisCh4Settings(**settings.model_dump())
        self.check_controller(controller)
        model = two_link_imi(p1=s.p1, p2=s.p2, p3=s.p3, fd1=s.fd1, fd2=s.fd2)  # what the controller knows
        n = model.n_joints
        ctrl = make_controller(controller, model, s)
        return Setup(
            model=perturbed_plant(model, s.plant_error, self.uncertain_parameters()),
            controller=ctrl,
            trajectory=SmoothSine(amplitude=s.amplitude, omega=s.omega, c=s.c),
            effectiveness=_effectiveness(s, n),
            q0=s.q0,
            dq0=s.dq0,
            options=s.simulation_options(),
        )


def _effectiveness(s: ThesisCh4Settings, n: int) -> Effectiveness:
    """Constant ``delta``, or a step from ``delta`` to ``delta_after`` at ``t_fault``."""
    before = per_joint("delta", s.delta, n)
    if (s.delta_after is None) != (s.t_fault is None):
        raise ParameterError("t_fault" if s.t_fault is None else "delta_after",
                             "a step fault needs both delta_after and t_fault")
    if s.delta_after is None:
        return ConstantEffectiveness(before)
    return StepFault(before, per_joint("delta_after", s.delta_after, n), t_fault=float(s.t_fault))


def make_controller(name: str, model: Any, s: ThesisCh4Settings) -> Controller:
    """Build the named controller from the settings' gains."""
    if name == "pd":
        return PD(model, kp=s.kp, kd=s.kd)
    if name == "ct":
        return ComputedTorque(model, kp=s.kp, kd=s.kd)
    if s.phi_hat0 == "true":
        phi0 = model.parameters
    elif s.phi_hat0 == "zero":
        phi0 = np.zeros(model.n_parameters)
    else:
        phi0 = s.phi_hat0
    gains: dict[str, Any] = dict(
        kr=s.kr, mu=s.mu, kn=s.kn, gamma_phi=s.gamma_phi, rho=s.rho, zeta=s.zeta, phi_hat0=phi0, strict=s.strict
    )
    if name == "sac":
        return SAC(model, **gains)
    est: dict[str, Any] = dict(
        gamma_delta=s.gamma_delta, delta_min=s.delta_min, delta_max=s.delta_max, delta_hat0=s.delta_hat0,
        update_sign=s.update_sign, **gains,
    )
    if name == "bac":
        return BAC(model, **est)
    return PAC(model, epsilon=s.epsilon, **est)
