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

from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from ..actuators.chain import (
    BacklashPWMActuation,
    LinearTorqueToPWM,
    Motor,
    PWMActuation,
    RateLimiter,
    Saturation,
)
from ..errors import ParameterError
from ..models.qarm import BREAKAWAY_VELOCITY, FRICTION_COULOMB, qarm_shoulder_elbow
from ..simulation.plant import JointLimits, Sensor
from ..trajectories.trajectories import SmoothSine
from .base import Scenario, Setup, parse_model, perturbed_plant
from .blocks import ControllerBlock, EffectivenessBlock, SimulationBlock

FIDELITY_LEVELS = ("ideal", "friction", "motor", "sensing", "limits", "hardware")
HARDWARE_FIT_PATH = Path(__file__).with_name("qarm_hardware_fit.json")  # written by adaptarm fit-ch5 --install
FIDELITY_DOC = {
    "ideal": "the thesis's simulation assumptions: rigid body only, Lambda tau delivered exactly",
    "friction": "+ identified viscous and Coulomb friction (smooth tanh, width 0.01 rad/s)",
    "motor": "+ torque-to-PWM, PWM saturation and rate limiter, motor electrics with back-EMF, rotor inertia",
    "sensing": "+ 4096-count encoder quantisation, speed channel for the velocity",
    "limits": "+ mechanical joint limits (shoulder +-85 deg, elbow -95..+75 deg)",
    "hardware": "+ the hardware effects fitted to Tables 5.1-5.5 (end load, Coulomb scale, differenced velocity and "
                "its filter, torque-to-PWM gains: adaptarm fit-ch5); a setting given explicitly wins",
}
CASES: dict[str, dict[str, Any]] = {
    "overdrive40": {"delta": 0.4, "delta_min": 0.2, "delta_max": 0.6, "delta_hat0": 0.5,
                    "gamma_phi_bac": 3.0, "gamma_phi_pac": 3.0, "gamma_delta": 5.0},
    "deficiency20": {"delta": -0.2, "delta_min": -0.9, "delta_max": -0.1, "delta_hat0": -0.5},
    "deficiency40": {"delta": -0.4, "delta_min": -0.9, "delta_max": -0.2, "delta_hat0": -0.5},
    "deficiency60": {"delta": -0.6, "delta_min": -0.9, "delta_max": -0.4, "delta_hat0": -0.5},
    "deficiency80": {"delta": -0.8, "delta_min": -0.9, "delta_max": -0.4, "delta_hat0": -0.5},
}
# what each case is, as ``adaptarm scenarios`` lists it: the actuator's error (delivered torque
# (1 + delta) times the commanded) and the thesis table it reproduces
CASE_DESCRIPTIONS: dict[str, str] = {
    "overdrive40": "QArm shoulder/elbow: 40 % overdrive, Table 5.1",
    "deficiency20": "QArm shoulder/elbow: 20 % deficiency, Table 5.2",
    "deficiency40": "QArm shoulder/elbow: 40 % deficiency, Table 5.3",
    "deficiency60": "QArm shoulder/elbow: 60 % deficiency, Table 5.4",
    "deficiency80": "QArm shoulder/elbow: 80 % deficiency, Table 5.5",
}


class QArmSettings(SimulationBlock, EffectivenessBlock, ControllerBlock):
    """Every setting of a chapter 5 QArm run (names as used by ``--set``): the shared simulation,
    effectiveness and controller blocks, and the QArm plant, PWM chain and trajectory."""

    n_joints = 2
    n_parameters = 6

    case: str
    fidelity: Literal["ideal", "friction", "motor", "sensing", "limits", "hardware"] = "motor"
    # plant
    m_L: float = Field(0.0, ge=0)
    q0_deg: list[float] = Field([0.0, 0.0], min_length=2, max_length=2)
    friction_width: float = Field(0.01, ge=0)
    plant_error: dict[str, float] | None = Field(
        None, description="relative error of the plant's inertial, friction and rotor parameters, e.g. {\"m2\": 0.1}")
    breakaway_torque: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        None, min_length=2, max_length=2,
        description="static friction at breakaway [N m] per joint, >= the identified Coulomb level (0.6701, 0.6156): "
                    "adds the Stribeck peak (off: Coulomb + viscous only)")
    breakaway_velocity: float | None = Field(
        None, gt=0, le=10, allow_inf_nan=False,
        description="where the Stribeck peak lies [rad/s], at most 10 (with breakaway_torque; 0.1)")
    # actuator chain
    pwm_limit: float = Field(0.4, gt=0, le=1)
    pwm_rate: float = Field(0.5, gt=0)
    pwm_scale: list[Annotated[float, Field(gt=0)]] = Field([1.0, 1.0], min_length=2, max_length=2)
    servos: list[Annotated[float, Field(gt=0)]] = Field([2.0, 1.0], min_length=2, max_length=2)
    back_emf: bool = True
    backlash_deg: list[Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)]] | None = Field(
        None, min_length=2, max_length=2,
        description="gear backlash per joint [deg] (the XM540's: 0.25): the rotor becomes a state behind a dead zone")
    gear_stiffness: float = Field(5000.0, gt=0, allow_inf_nan=False, description="the gear's contact stiffness [N m/rad]")
    gear_damping: float = Field(5.0, ge=0, allow_inf_nan=False, description="the gear's contact damping [N m s/rad]")
    current_limit_a: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="servo current limit [A] (the XM540's register default: 5.5; off: none)")
    winding_temperature_c: float | None = Field(
        None, ge=-40, le=150, allow_inf_nan=False,
        description="servo winding temperature [deg C]: R +0.393 %/K, Kt and Ke -0.12 %/K from 25 (off: datasheet figures)")
    # sensing: set at any level (below ``sensing`` the angle stays exact; from it, 4096 counts)
    velocity: Literal["speed", "difference"] = Field(
        "speed", description="the controller's velocity: the servo's speed channel, or the differenced encoder angle")
    velocity_cutoff_hz: float | None = Field(
        None, gt=0, allow_inf_nan=False, description="low-pass of the differenced angle [Hz] (velocity = difference; 50)")
    speed_unit_rpm: float | None = Field(
        None, gt=0, allow_inf_nan=False,
        description="resolution of the speed channel [rpm]; the XM540's Present Velocity unit is 0.229 (off: exact)")
    # trajectory
    amplitude_deg: list[float] = Field([10.0, 15.0], min_length=2, max_length=2)
    omega: float = Field(1.0, gt=0)
    c: float = Field(0.3, gt=0)
    regressor: Literal["derived", "as_printed"] = "derived"

    @model_validator(mode="after")
    def _sensing(self) -> QArmSettings:
        # each velocity option belongs to one channel: set on the other, it would be silently unused.  Under
        # fidelity hardware an unset velocity is the fit's (with_hardware_effects checks the merged settings)
        velocity = None if self.fidelity == "hardware" and "velocity" not in self.model_fields_set else self.velocity
        if velocity == "difference" and self.speed_unit_rpm is not None:
            raise ParameterError("speed_unit_rpm", "rounds the servo's speed channel: it needs velocity = speed "
                                                   "(velocity = difference differences the encoder angle instead)")
        if velocity == "speed" and self.velocity_cutoff_hz is not None:
            raise ParameterError("velocity_cutoff_hz", "filters the differenced angle: it needs velocity = difference")
        # plant and motor options act only where their layer is on: below it they would be silently unused
        level = FIDELITY_LEVELS.index(self.fidelity)
        if self.breakaway_velocity is not None and self.breakaway_torque is None:
            raise ParameterError("breakaway_velocity", "places the Stribeck peak: it needs breakaway_torque")
        if self.breakaway_torque is not None:
            if level < 1:
                raise ParameterError("breakaway_torque", "is friction: it needs fidelity friction or above "
                                                         f"(fidelity is {self.fidelity!r})")
            for value, coulomb, joint in zip(self.breakaway_torque, FRICTION_COULOMB[1:3], ("shoulder", "elbow"),
                                             strict=True):
                if value < coulomb:
                    raise ParameterError("breakaway_torque", f"must be >= the {joint}'s Coulomb friction {coulomb} N m "
                                                             f"(static friction is not below sliding), got {value}")
        for name in ("current_limit_a", "winding_temperature_c", "backlash_deg"):
            if getattr(self, name) is not None and level < 2:
                raise ParameterError(name, f"is a servo property: it needs fidelity motor or above (fidelity is {self.fidelity!r})")
        return self


def _check_friction_step(plant: Any, s: QArmSettings) -> None:
    """Friction's steepest slope (near zero speed) acts as a damper that the RK4 sub-step must resolve:
    ``slope h_sub / J <= 2`` (RK4's stability on the real axis ends at -2.8), with the joint's smallest
    inertia.  A Stribeck peak too high or too narrow would otherwise make the arm move more, not stick."""
    values = plant.theta_dict()
    width, w_st = values["friction_width"], np.sqrt(2.0) * values["breakaway_velocity"]
    h_sub = 1.0 / (s.rate_hz * s.substeps)
    grid = np.radians(np.linspace(-90.0, 90.0, 7))
    diag = np.min([np.diag(plant.inertia(np.array([a, b]))) for a in grid for b in grid], axis=0)
    for j, joint in enumerate(("2", "3")):
        slope = values[f"bv{joint}"] + np.sqrt(2.0 * np.e) * values[f"bs{joint}"] / w_st
        slope += values[f"bc{joint}"] / width if width > 0 else 0.0
        if slope * h_sub / diag[j] > 2.0:
            raise ParameterError("breakaway_torque", f"with breakaway_velocity {values['breakaway_velocity']:g} rad/s its "
                                                     f"Stribeck peak is so steep ({slope:.3g} N m s/rad at rest) that the "
                                                     f"{1e3 * h_sub:g} ms sub-step cannot follow it on the "
                                                     f"{'shoulder' if j == 0 else 'elbow'}: lower breakaway_torque, raise "
                                                     "breakaway_velocity or set more substeps")


def _check_gear_step(act: BacklashPWMActuation, plant: Any, q0: np.ndarray, s: QArmSettings) -> None:
    """The stiff gear contact must be resolved by the RK4 sub-step: ``omega h_sub <= 1.5`` (RK4 is stable to
    2.8 on an undamped oscillator; this keeps it accurate), with the links' smallest inertia over the
    arm's range."""
    grid = np.radians(np.linspace(-90.0, 90.0, 7))
    smallest = min(float(np.linalg.eigvalsh(plant.inertia(np.array([a, b])))[0]) for a in grid for b in grid)
    omega = act.contact_frequency(smallest)
    h_sub = 1.0 / (s.rate_hz * s.substeps)
    if omega * h_sub > 1.5:
        need = int(np.ceil(omega / (1.5 * s.rate_hz)))
        raise ParameterError("gear_stiffness", f"{s.gear_stiffness:g} N m/rad makes the gear contact ring at "
                                               f"{omega / (2 * np.pi):.0f} Hz, too fast for {s.substeps} sub-steps at "
                                               f"{s.rate_hz:g} Hz: lower it or set substeps >= {need}")


def with_hardware_effects(s: QArmSettings) -> QArmSettings:
    """The ``hardware`` fidelity: the ``limits`` level with the settings of the committed fit
    (:data:`HARDWARE_FIT_PATH`, from ``adaptarm fit-ch5``), where the user did not set them."""
    import json

    try:
        fit = json.loads(HARDWARE_FIT_PATH.read_text())
    except OSError:
        raise ParameterError("fidelity", f"'hardware' needs the fitted hardware effects in {HARDWARE_FIT_PATH.name}, "
                                         "which is missing: run 'adaptarm fit-ch5 --install'") from None
    fitted = {k: v for k, v in fit["settings"].items() if k != "fidelity" and k not in s.model_fields_set}
    if "plant_error" in s.model_fields_set and fit["settings"].get("plant_error"):  # a sweep's draws beside the fit's
        fitted["plant_error"] = {**fit["settings"]["plant_error"], **(s.plant_error or {})}
    if "velocity" in s.model_fields_set and s.velocity == "speed":
        fitted.pop("velocity_cutoff_hz", None)  # the user's speed channel: no differenced filter
    merged = {**s.model_dump(), **fitted, "fidelity": "limits"}
    # the class of s (with the settings of registered controllers); a rule the merge breaks names its setting
    return parse_model(type(s), merged, "fidelity")


# The campaign's values of the shared blocks' settings (section 5.1; our choices where it is silent).
CAMPAIGN_DEFAULTS: dict[str, Any] = {
    "t_final": 100.0, "rate_hz": 500.0, "substeps": 2, "state_bound": 1e3, "delta": -0.6,
    "kr": [40.0, 60.0], "mu": 3.0, "kn": 1.0, "rho": 1.0, "gamma_phi": 1.0, "gamma_phi_bac": 3.0,
    "gamma_delta": 0.5, "delta_min": -0.9, "delta_max": -0.4, "delta_hat0": -0.5, "epsilon": 0.1,
    "kp": [40.0, 60.0], "kd": [4.0, 4.0],
}


class QArmScenario(Scenario):
    """One chapter 5 case on the simulated QArm (shoulder/elbow)."""

    settings_model = QArmSettings
    parameter_aliases: ClassVar[dict[str, str]] = {"amplitude": "amplitude_deg", "q0": "q0_deg", "limit": "pwm_limit",
                                                   "rate": "pwm_rate", "scale": "pwm_scale"}
    description: ClassVar[str] = "QArm shoulder/elbow, chapter 5 case"  # each case its own (CASE_DESCRIPTIONS)

    def __init__(self, case: str) -> None:
        if case not in CASES:
            raise ParameterError("case", f"must be one of {', '.join(CASES)}, got {case!r}")
        self.case = case
        self.name = f"qarm-{case}"  # type: ignore[misc]
        self.description = CASE_DESCRIPTIONS[case]  # type: ignore[misc]

    def fixed_settings(self) -> dict[str, Any]:
        return {"case": self.case}

    def default_settings(self) -> dict[str, Any]:
        return {**CAMPAIGN_DEFAULTS, **CASES[self.case]}

    def uncertain_parameters(self) -> tuple[str, ...]:
        return ("m2", "m3", "m4", "lc2", "lc3", "lc4", "I2A", "I2L", "I3A", "I3L", "I4A", "I4L", "bv2", "bv3", "bc2",
                "bc3", "jr2", "jr3")

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, QArmSettings) else self.settings_model(**settings.model_dump())
        self.check_controller(controller)
        if s.fidelity == "hardware":
            s = with_hardware_effects(s)
        level = FIDELITY_LEVELS.index(s.fidelity)
        stribeck: dict[str, float] = {}
        if s.breakaway_torque is not None:  # the peak above the Coulomb level
            stribeck = {"bs2": s.breakaway_torque[0] - FRICTION_COULOMB[1], "bs3": s.breakaway_torque[1] - FRICTION_COULOMB[2],
                        "breakaway_velocity": BREAKAWAY_VELOCITY if s.breakaway_velocity is None else s.breakaway_velocity}
        plant = qarm_shoulder_elbow(
            friction=level >= 1, rotor_inertia=level >= 2, m_L=s.m_L, friction_width=s.friction_width, **stribeck
        )
        plant = perturbed_plant(plant, s.plant_error, self.uncertain_parameters())
        rotor = None
        if s.backlash_deg is not None:  # the rotor leaves the mass matrix for the drivetrain
            values = plant.theta_dict()
            rotor = np.array([values["jr2"], values["jr3"]])
            plant = plant.with_theta(jr2=0.0, jr3=0.0)
        nominal = qarm_shoulder_elbow(friction=False, regressor=s.regressor)  # what the controller knows
        ctrl = self.controller(controller, nominal, s)
        effect = s.effectiveness()
        actuation: Any = effect
        if level >= 2:
            chain = {"effectiveness": effect, "conversion": LinearTorqueToPWM(servos=s.servos, scale=s.pwm_scale),
                     "saturation": Saturation(limit=s.pwm_limit), "rate_limiter": RateLimiter(rate=s.pwm_rate),
                     "motor": Motor(servos=tuple(s.servos), back_emf=s.back_emf, current_limit=s.current_limit_a,
                                    temperature=s.winding_temperature_c)}
            if s.backlash_deg is None:
                actuation = PWMActuation(**chain)
            else:
                actuation = BacklashPWMActuation(**chain, backlash=np.radians(s.backlash_deg), rotor_inertia=rotor,
                                                 stiffness=s.gear_stiffness, damping=s.gear_damping)
                _check_gear_step(actuation, plant, np.radians(s.q0_deg), s)
        sensor = None
        sensing_options = s.velocity != "speed" or s.speed_unit_rpm is not None
        if level >= 3 or sensing_options:  # a sensing option acts at whatever level it is set
            sensor = Sensor(counts_per_rev=4096 if level >= 3 else None, velocity=s.velocity,
                            cutoff_hz=50.0 if s.velocity_cutoff_hz is None else s.velocity_cutoff_hz,
                            speed_unit=None if s.speed_unit_rpm is None else s.speed_unit_rpm * 2.0 * np.pi / 60.0)
        limits = JointLimits(np.radians([-85.0, -95.0]), np.radians([85.0, 75.0])) if level >= 4 else None
        if stribeck:
            _check_friction_step(plant, s)
        options = s.simulation_options()
        return Setup(
            model=plant, controller=ctrl,
            trajectory=SmoothSine(amplitude=np.radians(s.amplitude_deg), omega=s.omega, c=s.c),
            effectiveness=actuation, q0=np.radians(s.q0_deg), dq0=[0.0, 0.0], options=options,
            sensor=sensor, limits=limits,
        )
