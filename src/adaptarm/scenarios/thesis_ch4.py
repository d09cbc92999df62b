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

from typing import Any

from pydantic import BaseModel, Field

from ..models.two_link import THESIS_VALUES, two_link_imi
from ..trajectories.trajectories import SmoothSine
from .base import Scenario, Setup, perturbed_plant
from .blocks import ControllerBlock, EffectivenessBlock, PositiveVector, SimulationBlock


class ThesisCh4Settings(SimulationBlock, EffectivenessBlock, ControllerBlock):
    """Every setting of the chapter 4 study (names as used by ``--set``): the shared simulation,
    effectiveness and controller blocks with this study's defaults, and the two-link plant and
    trajectory (4.1)."""

    n_joints = 2
    n_parameters = 5

    # plant
    p1: float = Field(THESIS_VALUES["p1"], gt=0)
    p2: float = Field(THESIS_VALUES["p2"], gt=0)
    p3: float = Field(THESIS_VALUES["p3"], gt=0)
    fd1: float = Field(THESIS_VALUES["fd1"], ge=0)
    fd2: float = Field(THESIS_VALUES["fd2"], ge=0)
    plant_error: dict[str, float] | None = Field(
        None, description="relative error of the plant's p1..fd2 against the controller's model, e.g. {\"p1\": 0.1}")
    q0: list[float] = Field([0.5, 0.5], min_length=2, max_length=2)
    dq0: list[float] = Field([0.0, 0.0], min_length=2, max_length=2)
    # trajectory (4.1)
    amplitude: list[float] = Field([0.7, 1.2], min_length=2, max_length=2)
    omega: PositiveVector = 1.0
    c: PositiveVector = 0.3


# The study's values of the shared blocks' settings (the thesis's, and our choices where it is silent).
STUDY_DEFAULTS: dict[str, Any] = {
    "t_final": 40.0, "rate_hz": 1000.0, "substeps": 1, "state_bound": 1e4, "delta": -0.75,
    "kr": [0.55, 0.6], "mu": 1.5, "kn": 0.5, "rho": 0.35, "gamma_phi": 0.55, "gamma_delta": 25.0,
    "delta_min": -0.77, "delta_max": -0.5, "epsilon": 0.01, "kp": 15.0, "kd": 10.0,
}


class ThesisCh4(Scenario):
    name = "thesis-ch4"
    description = "Chapter 4: two-link arm, 75 % actuator deficiency, SAC vs BAC vs PAC"
    settings_model = ThesisCh4Settings

    def default_settings(self) -> dict[str, Any]:
        return dict(STUDY_DEFAULTS)

    def uncertain_parameters(self) -> tuple[str, ...]:
        return ("p1", "p2", "p3", "fd1", "fd2")

    def build(self, settings: BaseModel, controller: str) -> Setup:
        s = settings if isinstance(settings, ThesisCh4Settings) else self.settings_model(**settings.model_dump())
        self.check_controller(controller)
        model = two_link_imi(p1=s.p1, p2=s.p2, p3=s.p3, fd1=s.fd1, fd2=s.fd2)  # what the controller knows
        return Setup(
            model=perturbed_plant(model, s.plant_error, self.uncertain_parameters()),
            controller=self.controller(controller, model, s),
            trajectory=SmoothSine(amplitude=s.amplitude, omega=s.omega, c=s.c),
            effectiveness=s.effectiveness(),
            q0=s.q0,
            dq0=s.dq0,
            options=s.simulation_options(),
        )
