"""Scenarios on arms read from URDF files (``planar3``, ``arm7``): the thesis's controllers on three and
seven joints, with a per-joint deficiency (``delta`` one per joint) and a step fault on any joint
(``delta_after``, ``t_fault``).

The model is read once per process, when the scenario is first used (Pinocchio parses the file);
without Pinocchio the scenario says so.  Settings: the shared blocks, the trajectory (a smooth-start
sine per joint, as (4.1)), the initial state and ``plant_error`` on the bodies' parameters.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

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


class UrdfArmScenario(Scenario):
    """The thesis's study on the arm of a URDF file."""

    def __init__(self, name: str, path: Path | str, description: str, defaults: dict[str, Any],
                 fixed: dict[str, float] | None = None) -> None:
        self.name = name  # type: ignore[misc]
        self.description = description  # type: ignore[misc]
        self.path = Path(path)
        self._defaults = dict(defaults)
        self._fixed = dict(fixed or {})

    @cached_property
    def model(self) -> KernelModel:
        """The arm, read from its file on first use."""
        from ..models.urdf import from_urdf

        return from_urdf(self.path, fixed=self._fixed, name=self.name)

    @cached_property
    def settings_model(self) -> type[BaseModel]:  # type: ignore[override]
        arm = self.model
        return type(f"{self.name.title().replace('-', '')}Settings", (UrdfArmSettings,),
                    {"n_joints": arm.n_joints, "n_parameters": arm.n_parameters, "__module__": __name__})

    def default_settings(self) -> dict[str, Any]:
        return dict(self._defaults)

    def uncertain_parameters(self) -> tuple[str, ...]:
        return tuple(name for name in self.model.parameter_names if not name.endswith((".fv", ".fc")))

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, self.settings_model) else self.settings_model(**settings.model_dump())
        self.check_controller(controller)
        nominal = self.model  # what the controller knows
        n = nominal.n_joints
        plant = perturbed_plant(nominal, s.plant_error, self.uncertain_parameters())  # type: ignore[attr-defined]
        q0 = np.zeros(n) if s.q0 is None else s.per_joint("q0")  # type: ignore[attr-defined]
        return Setup(
            model=plant, controller=self.controller(controller, nominal, s),
            trajectory=SmoothSine(amplitude=s.per_joint("amplitude"), omega=s.omega, c=s.c),  # type: ignore[attr-defined]
            effectiveness=s.effectiveness(), q0=q0, dq0=np.zeros(n), options=s.simulation_options(),  # type: ignore[attr-defined]
        )


def shipped_scenarios() -> list[UrdfArmScenario]:
    """``planar3`` and ``arm7`` on the URDF files shipped with adaptarm."""
    from importlib import resources

    folder = Path(str(resources.files("adaptarm.models") / "urdf"))
    gains = {"rate_hz": 1000.0, "delta": -0.6, "delta_min": -0.9, "delta_max": -0.1, "kr": 2.0, "mu": 2.0, "kn": 0.5,
             "rho": 0.5, "gamma_phi": 0.1, "gamma_delta": 5.0, "epsilon": 0.05, "state_bound": 1e3}
    return [
        UrdfArmScenario("planar3", folder / "planar3.urdf", "three-joint planar arm (URDF), 60 % deficiency",
                        {**gains, "t_final": 20.0, "amplitude": [0.5, 0.4, 0.3]}),
        UrdfArmScenario("arm7", folder / "arm7.urdf", "seven-joint arm (URDF), 60 % deficiency",
                        {**gains, "t_final": 10.0, "amplitude": 0.3}),
    ]
