"""Scenario machinery: validated settings, ``--set key=value`` parsing, and a registry."""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ValidationError

from ..actuators.chain import Actuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError
from ..laws.controllers import Controller
from ..models.base import KernelModel
from ..simulation.options import SimulationOptions
from ..simulation.plant import JointLimits, Sensor
from ..simulation.result import SimulationResult
from ..simulation.simulator import simulate
from ..trajectories.trajectories import Trajectory


@dataclass(frozen=True)
class Setup:
    """Everything one run needs."""

    model: KernelModel
    controller: Controller
    trajectory: Trajectory
    effectiveness: Effectiveness | Actuation
    q0: Any
    dq0: Any
    options: SimulationOptions
    sensor: Sensor | None = None
    limits: JointLimits | None = None


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value: JSON (numbers, lists, true/false/null), ``a,b`` lists, else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    if "," in text:
        return [parse_value(part.strip()) for part in text.split(",")]
    return text


def parse_assignments(items: list[str] | None) -> dict[str, Any]:
    """Turn ``["key=value", ...]`` into a dict (values parsed by :func:`parse_value`)."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError("--set", f"expected key=value, got {item!r}")
        key, _, value = item.partition("=")
        out[key.strip()] = parse_value(value.strip())
    return out


def validation_message(exc: ValidationError) -> ParameterError:
    """A ParameterError naming the first offending setting."""
    err = exc.errors()[0]
    name = ".".join(str(p) for p in err["loc"]) or "settings"
    return ParameterError(name, err["msg"] + (f" (got {err['input']!r})" if "input" in err else ""))


def read_toml(path: str | Path, name: str) -> dict[str, Any]:
    """The table of a TOML file; an unreadable or invalid file is a ParameterError named ``name``."""
    import tomllib

    p = Path(path)
    try:
        return tomllib.loads(p.read_text())
    except OSError as exc:
        raise ParameterError(name, f"cannot read {p}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(name, f"{p} is not valid TOML: {exc}") from None


def parse_model(model: type[BaseModel], data: dict[str, Any], name: str,
                sections: dict[str, type[BaseModel]] | None = None) -> Any:
    """``model(**data)`` with its first error as a ParameterError: an unknown key lists the valid keys
    of its table (``sections`` maps a table's key to its model), a rule across keys is named ``name``."""
    try:
        return model(**data)
    except ValidationError as exc:
        err = exc.errors()[0]
        if not err["loc"]:  # a rule across keys
            raise ParameterError(name, str(err["msg"]).removeprefix("Value error, ")) from None
        if err["type"] == "extra_forbidden":
            where = ".".join(str(p) for p in err["loc"])
            scope = (sections or {}).get(str(err["loc"][0]), model) if len(err["loc"]) > 1 else model
            raise ParameterError(where, f"unknown key; valid keys: {', '.join(scope.model_fields)}") from None
        raise validation_message(exc) from None


class Scenario(ABC):
    """A named, fully specified study: settings model + how to build a run."""

    name: ClassVar[str]
    description: ClassVar[str]
    settings_model: ClassVar[type[BaseModel]]
    controllers: ClassVar[tuple[str, ...]]

    def settings(self, overrides: dict[str, Any] | None = None) -> BaseModel:
        """Default settings with ``overrides`` applied; unknown keys list the valid ones."""
        overrides = overrides or {}
        fixed = self.fixed_settings()
        valid = [k for k in self.settings_model.model_fields if k not in fixed]
        unknown = [k for k in overrides if k not in valid]
        if unknown:
            raise ParameterError(
                unknown[0], f"unknown setting for scenario {self.name!r}; valid keys: {', '.join(valid)}"
            )
        try:
            return self.settings_model(**{**fixed, **self.default_settings(), **overrides})
        except ValidationError as exc:
            raise validation_message(exc) from None

    def fixed_settings(self) -> dict[str, Any]:
        """Settings the scenario itself determines (not overridable)."""
        return {}

    def default_settings(self) -> dict[str, Any]:
        """Scenario-specific defaults on top of the settings model's own."""
        return {}

    @abstractmethod
    def build(self, settings: BaseModel, controller: str) -> Setup: ...

    def uncertain_parameters(self) -> tuple[str, ...]:
        """The plant's physical parameters a ``plant_error`` may perturb (sweeps draw errors on these)."""
        return ()

    def check_controller(self, controller: str) -> None:
        if controller not in self.controllers:
            raise ParameterError("controller", f"must be one of {', '.join(self.controllers)}, got {controller!r}")

    def run(self, settings: BaseModel, controller: str) -> SimulationResult:
        setup = self.build(settings, controller)
        meta = {"scenario": self.name, "settings": settings.model_dump(mode="json"), "settings_hash": settings_hash(settings)}
        return simulate(
            setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0,
            setup.options, meta=meta, sensor=setup.sensor, limits=setup.limits,
        )


def simulation_options(**values: Any) -> SimulationOptions:
    """``SimulationOptions`` from a scenario's settings; a rule it enforces (at most 5e7 samples, at
    least one) is a ParameterError naming the setting, as any other bad setting."""
    try:
        return SimulationOptions(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        name = ".".join(str(p) for p in err["loc"]) or "t_final"  # the cross-field rules are about t_final * rate_hz
        raise ParameterError(name, str(err["msg"]).removeprefix("Value error, ")) from None


def per_joint(name: str, value: Any, n: int) -> Any:
    """A setting given as one number for all joints or one per joint, as an array of ``n``."""
    import numpy as np

    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] not in (1, n)):
        raise ParameterError(name, f"expected one number or {n} (one per joint), got {value!r}")
    return np.broadcast_to(arr, (n,)).copy()


def perturbed_plant(model: KernelModel, errors: dict[str, float] | None, allowed: tuple[str, ...]) -> KernelModel:
    """``model`` with each named physical parameter scaled by ``1 + error`` (the setting ``plant_error``):
    the plant then differs from the model the controller knows."""
    if not errors:
        return model
    values = model.theta_dict()
    changes = {}
    for name, err in errors.items():
        if name not in allowed:
            raise ParameterError("plant_error", f"unknown parameter {name!r}; valid names: {', '.join(allowed)}")
        if not (isinstance(err, (int, float)) and not isinstance(err, bool) and -1.0 < float(err) < 1e6):
            raise ParameterError("plant_error", f"relative error of {name!r} must be a number > -1, got {err!r}")
        changes[name] = values[name] * (1.0 + float(err))
    return model.with_theta(**changes)


def settings_hash(settings: BaseModel) -> str:
    """Stable short hash of the settings (used to resume long jobs)."""
    blob = json.dumps(settings.model_dump(mode="json"), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
