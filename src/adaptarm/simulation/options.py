"""Validated simulation options."""

from __future__ import annotations

import math
import warnings
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import ParameterError

SolverMethod = Literal["RK45", "DOP853", "Radau", "BDF", "LSODA", "RK23"]


class DurationWarning(UserWarning):
    """A sampled run's ``t_final`` is not a whole number of controller periods: it ends at the nearest
    sample (the warning says when)."""


class SimulationOptions(BaseModel):
    """How to simulate.

    ``mode="sampled"`` (default, as on hardware): the controller runs every ``1/rate_hz`` s, its torque
    is held (zero-order hold), its adaptation state advances by one forward-Euler step per sample with
    bounds enforced, and the plant is integrated by ``substeps`` RK4 steps per sample.

    ``engine``: ``"auto"`` (default: compiled where every component has kernels and numba is
    installed, else Python, saying why in ``result.meta["engine_reason"]``), ``"python"`` (the
    reference) or ``"compiled"`` (numba, same kernels; an error if unsupported).  In continuous
    mode it is the closed loop's state derivative that runs compiled; ``solve_ivp`` integrates it.

    ``mode="continuous"``: controller and adaptation inside the ODE, integrated by
    :func:`scipy.integrate.solve_ivp` with ``method``, ``rtol``, ``atol``; signals recorded every
    ``record_dt`` s (default ``1/rate_hz``).

    ``record_every = k`` keeps every k-th sample (and the last) in the trace (continuous mode: records
    every ``k / rate_hz`` s, when ``record_dt`` is not given): a long run then fits in memory and on
    disk, while the metrics, stage fractions and bound counts, accumulated by the loop at every sample
    (continuous mode: computed on the controller-rate grid from the solver's dense output), stay exact.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    t_final: float = Field(20.0, gt=0.0, le=1e6, description="final time [s]")
    mode: Literal["sampled", "continuous"] = "sampled"
    rate_hz: float = Field(1000.0, gt=0.0, le=1e7, description="controller rate [Hz]")
    substeps: int = Field(1, ge=1, le=1000, description="RK4 plant steps per controller sample")
    method: SolverMethod = "RK45"
    rtol: float = Field(1e-8, gt=0.0, lt=1.0)
    atol: float = Field(1e-10, gt=0.0, lt=1.0)
    max_step: float = Field(math.inf, gt=0.0, allow_inf_nan=True, description="largest solver step [s] (continuous mode)")
    record_dt: float | None = Field(None, gt=0.0, description="recording interval, continuous mode [s]")
    record_every: int = Field(1, ge=1, le=10**6, description="sampled mode: record every k-th sample (and the last); "
                              "integrals, peaks and counts still accumulate at every sample")
    state_bound: float = Field(1e4, gt=0.0, description="|q|, |dq| and |controller state| beyond this = diverged")
    engine: Literal["python", "compiled", "auto"] = Field(
        "auto",
        description="'compiled' runs the numba loop (continuous mode: the state derivative), 'auto' uses it where supported",
    )

    def __init__(self, **values: Any) -> None:
        """Raises :class:`~adaptarm.errors.ParameterError` naming the option (not pydantic's error)."""
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise _option_error(exc) from None

    @model_validator(mode="after")
    def _check_samples(self) -> SimulationOptions:
        n = self.t_final * self.rate_hz
        if n < 1:
            raise ValueError(f"t_final * rate_hz must be >= 1 (one controller sample), got {n:g}")
        if n > 5e7:
            raise ValueError(f"t_final * rate_hz = {n:g} samples is too many (at most 5e7)")
        if self.mode == "sampled" and abs(n - round(n)) > 1e-9 * max(1.0, n):
            # a sampled run ends on a sample: say which, rather than refuse (a sweep may draw rate_hz at random)
            period = 1.0 / self.rate_hz
            warnings.warn(f"t_final = {self.t_final:g} s is not a whole number of controller periods (1/rate_hz = "
                          f"{period:g} s): the sampled run ends at the nearest sample, {round(n) * period:g} s "
                          f"(give {math.floor(n) * period:g} s or {math.ceil(n) * period:g} s to choose)",
                          DurationWarning, stacklevel=2)
        if self.record_dt is not None and self.record_dt > self.t_final:
            raise ValueError(f"record_dt = {self.record_dt:g} s is longer than t_final = {self.t_final:g} s")
        if self.record_dt is not None and self.mode == "sampled":
            raise ValueError("record_dt applies to continuous mode; a sampled run records every record_every-th sample")
        if self.record_dt is not None and self.record_every > 1:
            raise ValueError("record_dt and record_every both set: give one (record_every = k records every k/rate_hz s)")
        return self

    @property
    def recording_interval(self) -> float:
        """Continuous mode's recording interval: ``record_dt``, else ``record_every / rate_hz``."""
        return self.record_dt if self.record_dt is not None else self.record_every * self.period

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_samples(self) -> int:
        return int(round(self.t_final * self.rate_hz))


def _option_error(exc: ValidationError) -> ParameterError:
    err = exc.errors()[0]
    message = str(err["msg"]).removeprefix("Value error, ")
    if err["loc"]:
        name = str(err["loc"][0])
        if isinstance(err.get("input"), bool) and err["type"] in ("float_type", "int_type"):
            message = f"expected a number, not a boolean ({err['input']!r})"
        elif "input" in err and err["type"] != "finite_number":
            message += f" (got {err['input']!r})"
        return ParameterError(name, message)
    name = "record_dt" if "record_dt" in message else "t_final"  # t_final * rate_hz: the run is too short or too long
    return ParameterError(name, message)
