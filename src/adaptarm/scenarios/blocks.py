"""Settings blocks that every scenario embeds: simulation, effectiveness (the true delta and a step
fault) and the controllers' gains.

One validation path: each block declares its fields with their ranges, in strict mode (no booleans
or strings for numbers, finite numbers only), and checks the rules across its fields when it is
built; the scenario's settings class inherits the blocks and adds its own plant and trajectory
fields.  Per-joint fields (one number or one per joint) are checked against the scenario's
``n_joints``.  A rule is reported as a :class:`~adaptarm.errors.ParameterError` naming the setting as
the user types it (:func:`adaptarm.scenarios.base.parse_model`).  A registered controller's own
settings are a block of the same kind, composed into every scenario's settings
(:func:`adaptarm.scenarios.controllers.compose_settings`).
"""

from __future__ import annotations

import math
import warnings
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..actuators.effectiveness import ConstantEffectiveness, Effectiveness, StepFault
from ..errors import ParameterError
from ..simulation.options import SimulationOptions, SolverMethod


class PerJoint:
    """Marks a field given as one number for all joints or one per joint."""


class PerParameter:
    """Marks a field given as one number for all model parameters or one per parameter."""


PER_JOINT, PER_PARAMETER = PerJoint(), PerParameter()
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Vector = Annotated[float | list[float], PER_JOINT]
OptionalVector = Annotated[float | list[float] | None, PER_JOINT]
PositiveVector = Annotated[Positive | list[Positive], PER_JOINT]
NonNegativeVector = Annotated[NonNegative | list[NonNegative], PER_JOINT]
ParameterGain = Annotated[Positive | list[Positive], PER_PARAMETER]
OptionalParameterGain = Annotated[Positive | list[Positive] | None, PER_PARAMETER]


class SettingsWarning(UserWarning):
    """A setting is accepted but probably not what the user meant (e.g. the true delta outside the
    estimator's bounds)."""


class SettingsBlock(BaseModel):
    """Common configuration: unknown keys refused, frozen, strict types, finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
    n_joints: ClassVar[int] = 2
    n_parameters: ClassVar[int] = 5

    @model_validator(mode="after")
    def _lengths(self) -> SettingsBlock:
        for name, info in type(self).model_fields.items():
            value = getattr(self, name)
            if not isinstance(value, list):
                continue
            if any(isinstance(m, PerJoint) for m in info.metadata) and len(value) not in (1, self.n_joints):
                raise ParameterError(name, f"expected one number or {self.n_joints} (one per joint), got "
                                           f"{len(value)}: {_short(value)}")
            if any(isinstance(m, PerParameter) for m in info.metadata) and len(value) not in (1, self.n_parameters):
                raise ParameterError(name, f"expected one number or {self.n_parameters} (one per model parameter), "
                                           f"got {len(value)}: {_short(value)}")
        return self

    def per_joint(self, name: str) -> np.ndarray:
        """The per-joint field ``name`` as an array of ``n_joints``."""
        return np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (self.n_joints,)).copy()


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class SimulationBlock(SettingsBlock):
    """How to simulate (see :class:`~adaptarm.simulation.options.SimulationOptions`, whose limits
    these are: the block builds the options when it is validated)."""

    t_final: Positive = Field(20.0, description="final time [s]")
    mode: Literal["sampled", "continuous"] = "sampled"
    rate_hz: Positive = Field(1000.0, description="controller rate [Hz]")
    substeps: int = Field(1, ge=1, description="RK4 plant steps per sample")
    method: SolverMethod = "RK45"
    rtol: float = Field(1e-8, gt=0, lt=1)
    atol: float = Field(1e-10, gt=0, lt=1)
    record_dt: Positive | None = Field(None, description="recording interval, continuous mode [s]")
    record_every: int = Field(1, ge=1, description="sampled mode: record every k-th sample (metrics stay exact)")
    state_bound: Positive = Field(1e4, description="|q|, |dq|, |controller state| beyond this = diverged")
    engine: Literal["python", "compiled", "auto"] = "auto"
    metrics_from: float | Literal["t_fault"] | None = Field(
        None, description="start of the metrics' window [s]: summary.json and sweep tables add the metrics over "
                          "t >= metrics_from ('t_fault': from the step fault; null: no window), at most "
                          "t_final - 1/rate_hz, with every sample recorded")

    @field_validator("metrics_from", mode="before")
    @classmethod
    def _metrics_from_value(cls, value: Any) -> Any:
        # one message for every wrong kind, with the allowed values (not pydantic's per-branch errors)
        if value is None or value == "t_fault":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ParameterError("metrics_from", f"must be a time [s] >= 0 or 't_fault', got {_short(value)}")
        return float(value)

    @model_validator(mode="after")
    def _options(self) -> SimulationBlock:
        options = self.simulation_options()
        self.metrics_start(options)
        return self

    def simulation_options(self) -> SimulationOptions:
        """The :class:`SimulationOptions` of these settings; a rule they break names its setting."""
        return SimulationOptions(**{k: getattr(self, k) for k in SimulationBlock.model_fields if k not in METRIC_SETTINGS})

    def metrics_start(self, options: SimulationOptions | None = None) -> float | None:
        """Where the metrics' window starts [s] (``metrics_from``, or the step fault's ``t_fault``), or
        None without a window.  The window must hold at least one controller period before the run's
        last sample, and every sample must be recorded (its peak is read from the trace); a rule
        broken is a ParameterError naming ``metrics_from``."""
        from ..analysis.metrics import coarse_recording

        if self.metrics_from is None:
            return None
        options = options or self.simulation_options()
        if self.metrics_from == "t_fault":
            t_fault = getattr(self, "t_fault", None)
            if t_fault is None:
                raise ParameterError("metrics_from", "'t_fault' needs a step fault: set t_fault and delta_after")
            start, what = float(t_fault), f"'t_fault' (= {float(t_fault):g} s)"
        else:
            start, what = float(self.metrics_from), f"{self.metrics_from:g} s"
        last = options.n_samples * options.period if options.mode == "sampled" else options.t_final
        latest = last - options.period
        if start > latest + 1e-9 * max(1.0, last):
            raise ParameterError("metrics_from", f"must lie in [0, t_final - 1/rate_hz] = [0, {latest:g}] s (a window of "
                                                 f"at least one controller period), got {what}")
        coarse = coarse_recording(options.model_dump())
        if coarse is not None:
            raise ParameterError("metrics_from", f"a window needs every controller sample in the trace (its peak is read "
                                                 f"from it), and {coarse}")
        return start


METRIC_SETTINGS = ("metrics_from",)  # SimulationBlock's settings that are not SimulationOptions'


class EffectivenessBlock(SettingsBlock):
    """The true control effectiveness ``Lambda = I + delta``, optionally with a step fault."""

    delta: Vector = Field(-0.5, description="true delta (one or one per joint), > -1")
    delta_after: OptionalVector = Field(None, description="delta after a step fault at t_fault (None: no fault)")
    t_fault: NonNegative | None = Field(None, description="time of the step fault [s] (with delta_after)")

    @model_validator(mode="after")
    def _effectiveness_rules(self) -> EffectivenessBlock:
        for name in ("delta", "delta_after"):
            if getattr(self, name) is not None and np.any(self.per_joint(name) <= -1.0):
                raise ParameterError(name, f"must be > -1 (an actuator that delivers nothing or reverses), got "
                                           f"{_short(getattr(self, name))}")
        if (self.delta_after is None) != (self.t_fault is None):
            raise ParameterError("t_fault" if self.t_fault is None else "delta_after",
                                 "a step fault needs both delta_after and t_fault")
        t_final = getattr(self, "t_final", math.inf)
        if self.t_fault is not None and self.t_fault > t_final:
            raise ParameterError("t_fault", f"must be <= t_final = {t_final:g} s, got {self.t_fault:g}")
        return self

    def effectiveness(self) -> Effectiveness:
        """Constant ``delta``, or a step from ``delta`` to ``delta_after`` at ``t_fault``."""
        before = self.per_joint("delta")
        if self.delta_after is None:
            return ConstantEffectiveness(before)
        return StepFault(before, self.per_joint("delta_after"), t_fault=float(self.t_fault))  # type: ignore[arg-type]


class ControllerBlock(SettingsBlock):
    """The gains of every built-in controller (validated whichever controller runs).

    ``gamma_phi_sac``, ``gamma_phi_bac`` and ``gamma_phi_pac`` override ``gamma_phi`` for one law
    (the thesis's chapter 5 uses different Gamma for BAC and PAC).  A ``gamma_phi`` the user sets
    replaces a scenario's per-law defaults (``Scenario.settings``): it applies to every law except
    those whose own ``gamma_phi_<law>`` is set as well.
    """

    kr: PositiveVector = Field(1.0, description="Kr, the gain on the filtered error r")
    mu: PositiveVector = Field(1.0, description="error filter r = de + mu e")
    kn: NonNegative = Field(0.5, description="nonlinear damping gain")
    rho: NonNegative = Field(1.0, description="rho of the robust term (0: none)")
    zeta: list[Positive] | None = Field(None, min_length=4, max_length=4,
                                        description="(zeta1..zeta4) of the bounding function (3.16); replaces rho")
    gamma_phi: ParameterGain = Field(1.0, description="Gamma, the parameter adaptation gain (one or one per parameter)")
    gamma_phi_sac: OptionalParameterGain = None
    gamma_phi_bac: OptionalParameterGain = None
    gamma_phi_pac: OptionalParameterGain = None
    gamma_delta: PositiveVector = Field(1.0, description="gamma, the effectiveness adaptation gain")
    delta_min: Vector = Field(-0.9, description="lower bound of delta_hat, > -1")
    delta_max: Vector = Field(-0.1, description="upper bound of delta_hat")
    delta_hat0: OptionalVector = Field(None, description="initial delta_hat (default: the bounds' midpoint)")
    phi_hat0: Literal["true", "zero"] | list[float] = "true"
    epsilon: Positive = Field(0.01, description="PAC's projection boundary layer")
    update_sign: Literal["proof", "as_printed"] = "proof"
    strict: bool = False
    kp: PositiveVector = Field(15.0, description="PD/CT proportional gain")
    kd: PositiveVector = Field(10.0, description="PD/CT derivative gain")

    @model_validator(mode="after")
    def _gain_rules(self) -> ControllerBlock:
        lo, hi = self.per_joint("delta_min"), self.per_joint("delta_max")
        if np.any(lo <= -1.0):
            raise ParameterError("delta_min", f"must be > -1 (so that I + delta_hat stays invertible), got "
                                              f"{_short(self.delta_min)}")
        if np.any(lo >= hi):
            raise ParameterError("delta_min", f"must be < delta_max component-wise, got {_short(self.delta_min)} vs "
                                              f"{_short(self.delta_max)}")
        if self.delta_hat0 is not None:
            d0 = self.per_joint("delta_hat0")
            if np.any(d0 < lo) or np.any(d0 > hi):
                raise ParameterError("delta_hat0", f"must lie in [delta_min, delta_max] = [{_short(self.delta_min)}, "
                                                   f"{_short(self.delta_max)}], got {_short(self.delta_hat0)}")
        if isinstance(self.phi_hat0, list) and len(self.phi_hat0) != self.n_parameters:
            raise ParameterError("phi_hat0", f"expected 'true', 'zero' or {self.n_parameters} numbers (one per "
                                             f"model parameter), got {len(self.phi_hat0)}")
        delta = getattr(self, "delta", None)
        if delta is not None:
            true = np.broadcast_to(np.asarray(delta, dtype=float), (self.n_joints,))
            if np.any(true < lo) or np.any(true > hi):
                warnings.warn(f"the true delta {_short(delta)} lies outside the estimator's bounds [delta_min, "
                              f"delta_max] = [{_short(self.delta_min)}, {_short(self.delta_max)}]: BAC and PAC "
                              "cannot reach it", SettingsWarning, stacklevel=2)
        return self

    def gamma_phi_for(self, controller: str) -> Any:
        """Gamma for ``controller``: its own override, else ``gamma_phi``."""
        own = getattr(self, f"gamma_phi_{controller}", None)
        return self.gamma_phi if own is None else own
