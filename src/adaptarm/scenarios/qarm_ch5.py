"""QArm scenarios ``qarm-<case>`` and the chapter 5 campaign settings (section 5.1).

Printed in the thesis and used as is: Kr = diag(40, 60), kn = 1, mu = 3 I2; Gamma = 1 I6 (PAC) and 3 I6
(BAC), gamma = 0.5 I2; in the 40 % overdrive case Gamma = 3 I6 and gamma = 5 I2 for both; epsilon = 0.1;
bounds [0.2, 0.6] with delta_hat(0) = 0.5 (overdrive) and [-0.9, dmax] with dmax = -0.1, -0.2, -0.4,
-0.4 for 20, 40, 60, 80 % deficiency and delta_hat(0) = -0.5; shoulder 10 deg and elbow 15 deg
amplitude, period "about 6.25 s"; 100 s runs; 500 Hz (Quanser's examples); PWM saturation +-0.4 and
rate limit +-0.5 /s.  SAC uses Gamma = 1 I6 (section 3.1.1).

Not stated, our choices (overridable; the report shows the sensitivity): omega = 1 rad/s (period
6.28 s) and c = 0.3 as in (4.1); start at home at rest; phi_hat(0) = the nominal parameters of
qarm.md; rho = 1; the linear torque-to-PWM law (2.10) with the shoulder's two servos sharing its
torque; fidelity ``motor`` (friction, PWM chain, back-EMF, rotor inertia).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..actuators.chain import LinearTorqueToPWM, Motor, PWMActuation, RateLimiter, Saturation
from ..actuators.effectiveness import ConstantEffectiveness
from ..errors import ParameterError
from ..laws.controllers import BAC, PAC, PD, SAC, ComputedTorque, Controller
from ..models.qarm import qarm_shoulder_elbow
from ..simulation.options import SimulationOptions, SolverMethod
from ..simulation.plant import JointLimits, Sensor
from ..trajectories.trajectories import SmoothSine
from .base import Scenario, Setup, per_joint, perturbed_plant, simulation_options

FIDELITY_LEVELS = ("ideal", "friction", "motor", "sensing", "limits")
FIDELITY_DOC = {
    "ideal": "the thesis's simulation assumptions: rigid body only, Lambda tau delivered exactly",
    "friction": "+ identified viscous and Coulomb friction (smooth tanh, width 0.01 rad/s)",
    "motor": "+ torque-to-PWM, PWM saturation and rate limiter, motor electrics with back-EMF, rotor inertia",
    "sensing": "+ 4096-count encoder quantisation, speed channel for the velocity",
    "limits": "+ mechanical joint limits (shoulder +-85 deg, elbow -95..+75 deg)",
}
CASES: dict[str, dict[str, Any]] = {
    "overdrive40": {"delta": 0.4, "delta_min": 0.2, "delta_max": 0.6, "delta_hat0": 0.5,
                    "gamma_phi_bac": 3.0, "gamma_phi_pac": 3.0, "gamma_delta": 5.0},
    "deficiency20": {"delta": -0.2, "delta_min": -0.9, "delta_max": -0.1, "delta_hat0": -0.5},
    "deficiency40": {"delta": -0.4, "delta_min": -0.9, "delta_max": -0.2, "delta_hat0": -0.5},
    "deficiency60": {"delta": -0.6, "delta_min": -0.9, "delta_max": -0.4, "delta_hat0": -0.5},
    "deficiency80": {"delta": -0.8, "delta_min": -0.9, "delta_max": -0.4, "delta_hat0": -0.5},
}
Vector = float | list[float]


class QArmSettings(BaseModel):
    """Every setting of a chapter 5 QArm run (names as used by ``--set``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    case: str
    fidelity: Literal["ideal", "friction", "motor", "sensing", "limits"] = "motor"
    # simulation
    t_final: float = Field(100.0, gt=0)
    rate_hz: float = Field(500.0, gt=0)
    substeps: int = Field(2, ge=1)
    mode: Literal["sampled", "continuous"] = "sampled"
    method: SolverMethod = "RK45"
    rtol: float = Field(1e-8, gt=0, lt=1)
    atol: float = Field(1e-10, gt=0, lt=1)
    state_bound: float = Field(1e3, gt=0)
    engine: Literal["python", "compiled", "auto"] = "auto"
    # plant
    delta: Vector = -0.6
    m_L: float = Field(0.0, ge=0)
    q0_deg: list[float] = [0.0, 0.0]
    friction_width: float = Field(0.01, ge=0)
    plant_error: dict[str, float] | None = Field(
        None, description="relative error of the plant's inertial, friction and rotor parameters, e.g. {\"m2\": 0.1}")
    # actuator chain
    pwm_limit: float = Field(0.4, gt=0, le=1)
    pwm_rate: float = Field(0.5, gt=0)
    pwm_scale: list[float] = [1.0, 1.0]
    servos: list[float] = [2.0, 1.0]
    back_emf: bool = True
    velocity: Literal["speed", "difference"] = "speed"
    # trajectory
    amplitude_deg: list[float] = [10.0, 15.0]
    omega: float = Field(1.0, gt=0)
    c: float = Field(0.3, gt=0)
    # controllers
    kr: Vector = [40.0, 60.0]
    mu: Vector = 3.0
    kn: float = 1.0
    rho: float = 1.0
    gamma_phi_sac: Vector = 1.0
    gamma_phi_bac: Vector = 3.0
    gamma_phi_pac: Vector = 1.0
    gamma_delta: Vector = 0.5
    delta_min: Vector = -0.9
    delta_max: Vector = -0.4
    delta_hat0: Vector = -0.5
    epsilon: float = 0.1
    phi_hat0: Literal["true", "zero"] | list[float] = "true"
    update_sign: Literal["proof", "as_printed"] = "proof"
    regressor: Literal["derived", "as_printed"] = "derived"
    strict: bool = False
    kp: Vector = [40.0, 60.0]
    kd: Vector = [4.0, 4.0]


class QArmScenario(Scenario):
    """One chapter 5 case on the simulated QArm (shoulder/elbow)."""

    settings_model = QArmSettings
    controllers = ("sac", "bac", "pac", "pd", "ct")
    description: ClassVar[str] = "QArm shoulder/elbow, chapter 5 case"

    def __init__(self, case: str) -> None:
        if case not in CASES:
            raise ParameterError("case", f"must be one of {', '.join(CASES)}, got {case!r}")
        self.case = case
        self.name = f"qarm-{case}"  # type: ignore[misc]

    def fixed_settings(self) -> dict[str, Any]:
        return {"case": self.case}

    def default_settings(self) -> dict[str, Any]:
        return dict(CASES[self.case])

    def uncertain_parameters(self) -> tuple[str, ...]:
        return ("m2", "m3", "m4", "lc2", "lc3", "lc4", "I2A", "I2L", "I3A", "I3L", "I4A", "I4L", "bv2", "bv3", "bc2",
                "bc3", "jr2", "jr3")

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, QArmSettings) else QArmSettings(**settings.model_dump())
        self.check_controller(controller)
        level = FIDELITY_LEVELS.index(s.fidelity)
        plant = qarm_shoulder_elbow(
            friction=level >= 1, rotor_inertia=level >= 2, m_L=s.m_L, friction_width=s.friction_width
        )
        plant = perturbed_plant(plant, s.plant_error, self.uncertain_parameters())
        nominal = qarm_shoulder_elbow(friction=False, regressor=s.regressor)  # what the controller knows
        ctrl = _controller(controller, nominal, s)
        effect = ConstantEffectiveness(per_joint("delta", s.delta, 2))
        actuation: Any = effect
        if level >= 2:
            actuation = PWMActuation(
                effectiveness=effect,
                conversion=LinearTorqueToPWM(servos=s.servos, scale=s.pwm_scale),
                saturation=Saturation(limit=s.pwm_limit),
                rate_limiter=RateLimiter(rate=s.pwm_rate),
                motor=Motor(servos=tuple(s.servos), back_emf=s.back_emf),
            )
        sensor = Sensor(counts_per_rev=4096, velocity=s.velocity) if level >= 3 else None
        limits = JointLimits(np.radians([-85.0, -95.0]), np.radians([85.0, 75.0])) if level >= 4 else None
        options = simulation_options(
            t_final=s.t_final, mode=s.mode, rate_hz=s.rate_hz, substeps=s.substeps, method=s.method,
            rtol=s.rtol, atol=s.atol, state_bound=s.state_bound, engine=s.engine,
        )
        return Setup(
            model=plant, controller=ctrl,
            trajectory=SmoothSine(amplitude=np.radians(s.amplitude_deg), omega=s.omega, c=s.c),
            effectiveness=actuation, q0=np.radians(s.q0_deg), dq0=[0.0, 0.0], options=options,
            sensor=sensor, limits=limits,
        )


def _controller(name: str, nominal: Any, s: QArmSettings) -> Controller:
    if name == "pd":
        return PD(nominal, kp=s.kp, kd=s.kd)
    if name == "ct":
        return ComputedTorque(nominal, kp=s.kp, kd=s.kd)
    phi0 = {"true": nominal.parameters, "zero": np.zeros(6)}.get(s.phi_hat0, s.phi_hat0)  # type: ignore[arg-type]
    gamma_phi = {"sac": s.gamma_phi_sac, "bac": s.gamma_phi_bac, "pac": s.gamma_phi_pac}[name]
    gains: dict[str, Any] = dict(kr=s.kr, mu=s.mu, kn=s.kn, rho=s.rho, gamma_phi=gamma_phi, phi_hat0=phi0, strict=s.strict)
    if name == "sac":
        return SAC(nominal, **gains)
    est = dict(gamma_delta=s.gamma_delta, delta_min=s.delta_min, delta_max=s.delta_max, delta_hat0=s.delta_hat0,
               update_sign=s.update_sign, **gains)
    if name == "bac":
        return BAC(nominal, **est)
    return PAC(nominal, epsilon=s.epsilon, **est)
