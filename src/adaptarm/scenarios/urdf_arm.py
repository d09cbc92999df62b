"""Scenarios on arms read from URDF files (``planar3``, ``arm7``): the thesis's controllers on three and
seven joints, with a per-joint deficiency (``delta`` one per joint) and a step fault on any joint
(``delta_after``, ``t_fault``).

The model is read once per process, when the scenario is first used (Pinocchio parses the file);
without Pinocchio the scenario says so.  Settings: the shared blocks, the trajectory (a smooth-start
sine per joint, as (4.1)), the initial state and ``plant_error`` on the bodies' parameters.
"""

from __future__ import annotations

from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from ..errors import ParameterError
from ..models.base import KernelModel
from ..trajectories.trajectories import SmoothSine
from .base import Scenario, Setup, perturbed_plant
from .blocks import ControllerBlock, EffectivenessBlock, OptionalVector, PositiveVector, SimulationBlock, Vector


class UrdfArmSettings(SimulationBlock, EffectivenessBlock, ControllerBlock):
    """Every setting of a URDF-arm run; ``n_joints`` and ``n_parameters`` are the arm's."""

    plant_error: dict[str, float] | None = Field(
        None, description="relative error of the plant's body parameters against the controller's model")
    q0: OptionalVector = Field(None, description="initial joint angles [rad] (default: 0)")
    amplitude: Vector = Field(0.3, description="amplitude of each joint's sine [rad]")
    omega: PositiveVector = Field(1.0, description="[rad/s]")
    c: PositiveVector = Field(0.3, description="smooth start 1 - exp(-c t^3)")
    base_parameters: bool = Field(False, description="the adaptive laws estimate the base parameters only "
                                                     "(the fewest that determine the dynamics)")


class UrdfArmScenario(Scenario):
    """The thesis's study on the arm of a URDF file."""

    def __init__(self, name: str, path: Path | str, description: str, defaults: dict[str, Any],
                 fixed: dict[str, float] | None = None, rotor_inertia: dict[str, float] | None = None) -> None:
        self.name = name  # type: ignore[misc]
        self.description = description  # type: ignore[misc]
        self.path = Path(path)
        self._defaults = dict(defaults)
        self._fixed = dict(fixed or {})
        self._rotor_inertia = dict(rotor_inertia or {})

    @cached_property
    def model(self) -> KernelModel:
        """The arm, read from its file on first use."""
        from ..models.urdf import from_urdf

        return from_urdf(self.path, fixed=self._fixed, rotor_inertia=self._rotor_inertia or None, name=self.name)

    @cached_property
    def base_model(self) -> KernelModel:
        """The arm with its regressor reduced to the base parameters (computed once, seeded)."""
        from ..models.identifiable import base_model

        return base_model(self.model)

    @cached_property
    def settings_model(self) -> type[BaseModel]:  # type: ignore[override]
        arm = self.model
        return type(f"{self.name.title().replace('-', '')}Settings", (UrdfArmSettings,),
                    {"n_joints": arm.n_joints, "n_parameters": arm.n_parameters, "__module__": __name__})

    def default_settings(self) -> dict[str, Any]:
        return dict(self._defaults)

    def uncertain_parameters(self) -> tuple[str, ...]:
        return tuple(name for name in self.model.parameter_names if not name.endswith((".fv", ".fc", ".Ia")))

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, self.settings_model) else self.settings_model(**settings.model_dump())
        self.check_controller(controller)
        n = self.model.n_joints
        plant = perturbed_plant(self.model, s.plant_error, self.uncertain_parameters())  # type: ignore[attr-defined]
        nominal = self.model  # what the controller knows: the full parameters, or their base combinations
        if s.base_parameters:  # type: ignore[attr-defined]
            # lists are one entry per full parameter (what the settings check): not the base ones
            for key in ("gamma_phi", "gamma_phi_sac", "gamma_phi_bac", "gamma_phi_pac", "phi_hat0"):
                value = getattr(s, key)
                if isinstance(value, list) or (key != "phi_hat0" and value is not None and np.ndim(value) > 0):
                    raise ParameterError(key, "with base_parameters = true, give one number ('true' or 'zero' for "
                                              "phi_hat0): a list has one entry per full parameter")
            nominal = self.base_model
        q0 = np.zeros(n) if s.q0 is None else s.per_joint("q0")  # type: ignore[attr-defined]
        return Setup(
            model=plant, controller=self.controller(controller, nominal, s),
            trajectory=SmoothSine(amplitude=s.per_joint("amplitude"), omega=s.omega, c=s.c),  # type: ignore[attr-defined]
            effectiveness=s.effectiveness(), q0=q0, dq0=np.zeros(n), options=s.simulation_options(),  # type: ignore[attr-defined]
        )


# the gains of the shipped URDF scenarios, and of ``urdf:PATH``
URDF_GAINS = {"rate_hz": 1000.0, "delta": -0.6, "delta_min": -0.9, "delta_max": -0.1, "kr": 2.0, "mu": 2.0, "kn": 0.5,
              "rho": 0.5, "gamma_phi": 0.1, "gamma_delta": 5.0, "epsilon": 0.05, "state_bound": 1e3}


@lru_cache(maxsize=16)
def _urdf_file_scenario(path: Path, _state: tuple[int, int]) -> UrdfArmScenario:
    sc = UrdfArmScenario(f"urdf:{path}", path, f"the arm of {path.name} (URDF), 60 % deficiency",
                         {**URDF_GAINS, "t_final": 10.0})
    sc.model  # noqa: B018 - read (and check) the file now: a bad one is an error naming it
    return sc


def urdf_file_scenario(path: str | Path) -> UrdfArmScenario:
    """The thesis's study on the arm of a URDF file, every movable joint actuated: the scenario
    ``urdf:PATH`` (``adaptarm run urdf:my_arm.urdf``, ``scenario = "urdf:my_arm.urdf"`` in a sweep).
    The file is read once per process and again when it changes; a missing or malformed file is a
    ``ParameterError``.  To lock
    joints, add rotor inertias or change the defaults, build a :class:`UrdfArmScenario` and register
    it (:func:`~adaptarm.scenarios.register_scenario`)."""
    if not str(path).strip():
        raise ParameterError("scenario", "'urdf:' needs a file: urdf:PATH (e.g. urdf:my_arm.urdf)")
    file = Path(path).expanduser().resolve()
    try:
        stat = file.stat()
        state = (stat.st_mtime_ns, stat.st_size)  # an edited file is read again
    except OSError:
        state = (0, 0)
    try:
        return _urdf_file_scenario(file, state)
    except ParameterError as exc:
        raise ParameterError("scenario", f"urdf:{path}: {exc.message}") from None


# reflected rotor inertias [kg m^2] of a geared 7-joint arm (motor rotor ~1e-5-3e-5 kg m^2 times a
# 100:1 reduction squared): an assumption of this synthetic arm, not a published figure; the laws
# estimate them with the bodies' parameters
ARM7_ROTOR_INERTIA = {"joint1": 0.3, "joint2": 0.3, "joint3": 0.2, "joint4": 0.2, "joint5": 0.1, "joint6": 0.1,
                      "joint7": 0.05}


# arm7's gains where the proof's premises hold on its runs (``adaptarm verify arm7`` passes): along them
# ||X|| / ||z|| of (3.28) reaches 11.3, so rho = 20 bounds it (3.29) where URDF_GAINS' 0.5 does not;
# kn = 0.15 keeps kn rho^2 = 60 inside what the 1 kHz loop and the wrist's small inertia allow
# (kn >= 1/(4 min(kr, mu)) = 0.125 for (3.37)); the estimate starts at the healthy end of its bounds,
# where PAC's projection acts
ARM7_PROOF_GAINS = {"rho": 20.0, "kn": 0.15, "delta_hat0": -0.12}


PLANAR3_ROTOR_INERTIA = {"joint1": 0.05, "joint2": 0.03, "joint3": 0.01}  # likewise assumed


def shipped_scenarios() -> list[UrdfArmScenario]:
    """``planar3`` and ``arm7`` on the URDF files shipped with adaptarm."""
    from importlib import resources

    folder = Path(str(resources.files("adaptarm.models") / "urdf"))
    gains = URDF_GAINS
    return [
        UrdfArmScenario("planar3", folder / "planar3.urdf", "three-joint planar arm (URDF), 60 % deficiency",
                        {**gains, "t_final": 20.0, "amplitude": [0.5, 0.4, 0.3]}, rotor_inertia=PLANAR3_ROTOR_INERTIA),
        UrdfArmScenario("arm7", folder / "arm7.urdf", "seven-joint arm (URDF), 60 % deficiency",
                        {**gains, **ARM7_PROOF_GAINS, "t_final": 10.0, "amplitude": 0.3}, rotor_inertia=ARM7_ROTOR_INERTIA),
    ]
