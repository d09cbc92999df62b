"""Scenario machinery: validated settings, ``--set key=value`` parsing, and a registry."""

from __future__ import annotations

import difflib
import hashlib
import json
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ValidationError

from ..actuators.chain import Actuation
from ..actuators.effectiveness import Effectiveness
from ..errors import ParameterError, SimulationDiverged
from ..laws.controllers import Controller
from ..models.base import KernelModel
from ..simulation.options import SimulationOptions
from ..simulation.plant import JointLimits, Sensor
from ..simulation.result import SimulationResult
from ..simulation.simulator import simulate
from ..trajectories.trajectories import Trajectory
from .blocks import ControllerBlock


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


MAX_VALUE_CHARS = 10_000  # a --set value longer than this is refused before it is parsed


def parse_value(text: str, name: str = "--set") -> Any:
    """Parse a ``--set`` value: JSON (numbers, lists, true/false/null), ``a,b`` lists, else a string.

    A value over :data:`MAX_VALUE_CHARS` characters, a number of thousands of digits or a list nested
    too deep is a ParameterError naming ``name``."""
    if len(text) > MAX_VALUE_CHARS:
        raise ParameterError(name, f"value of {len(text)} characters is too long (at most {MAX_VALUE_CHARS})")
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    except (ValueError, RecursionError) as exc:  # 5000-digit integers, lists nested 5000 deep
        raise ParameterError(name, f"value cannot be read: {str(exc)[:100]}") from None
    if "," in text:
        return [parse_value(part.strip(), name) for part in text.split(",")]
    return text


def parse_assignments(items: list[str] | None) -> dict[str, Any]:
    """Turn ``["key=value", ...]`` into a dict (values parsed by :func:`parse_value`); a key given twice
    or empty is an error."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError("--set", f"expected key=value, got {_short_repr(item)}")
        key, _, value = item.partition("=")
        key = key.strip()
        shown = key if len(key) <= 60 else key[:57] + "..."
        if not key:
            raise ParameterError("--set", f"empty key in {_short_repr(item)}")
        if key in out:
            raise ParameterError(shown, "given twice (each setting once)")
        out[key] = parse_value(value.strip(), shown)
    return out


_TYPE_ERRORS = ("float_type", "int_type", "list_type", "string_type", "bool_type", "dict_type", "literal_error",
                "none_required", "is_instance_of", "finite_number")


def _setting_name(loc: tuple[Any, ...]) -> str:
    """The setting as the user types it: the field, and a list index (``kr[1]``), without pydantic's
    union-branch tags (``kr.list[...]``)."""
    if not loc:
        return "settings"
    name = str(loc[0])
    for part in loc[1:]:
        if isinstance(part, int):
            name += f"[{part}]"
        elif str(part).isidentifier() and part not in _BRANCH_TAGS:  # a nested table's key
            name += f".{part}"
    return name


_BRANCH_TAGS = frozenset(("float", "int", "str", "bool", "none", "list", "dict", "tuple"))


def validation_message(exc: ValidationError) -> ParameterError:
    """A ParameterError naming the offending setting: a rule a validator raised as a ParameterError
    is passed on as it is; of the errors of a union (``float | list[float]``) the most specific one."""
    errors = exc.errors()
    for err in errors:
        inner = (err.get("ctx") or {}).get("error")
        if isinstance(inner, ParameterError):
            return inner
    first_loc = errors[0]["loc"][:1]
    same = [e for e in errors if e["loc"][:1] == first_loc]
    specific = [e for e in same if e["type"] not in _TYPE_ERRORS] or same
    err = max(specific, key=lambda e: len(e["loc"])) if specific is not same else specific[0]
    name = _setting_name(tuple(err["loc"]))
    message = str(err["msg"]).removeprefix("Value error, ")
    if err["type"] in ("float_type", "int_type") and isinstance(err.get("input"), bool):
        message = f"expected a number, not a boolean ({err['input']!r})"
    elif err["type"] == "finite_number":
        message = "must be a finite number"
    elif "input" in err and not isinstance(err["input"], dict):
        message += f" (got {_short_repr(err['input'])})"
    return ParameterError(name, message)


def _short_repr(value: Any, limit: int = 80) -> str:
    text = repr(value) if not isinstance(value, (list, tuple)) or len(value) < 50 else f"a list of {len(value)} items"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_toml(path: str | Path, name: str) -> dict[str, Any]:
    """The table of a TOML file; an unreadable, non-UTF-8, invalid or too deeply nested file is a
    ParameterError named ``name`` (:func:`adaptarm._toml.load_toml`)."""
    from .._toml import load_toml

    return load_toml(path, name)


def parse_model(model: type[BaseModel], data: dict[str, Any], name: str,
                sections: dict[str, type[BaseModel]] | None = None) -> Any:
    """``model(**data)`` with its first error as a ParameterError: an unknown key lists the valid keys
    of its table (``sections`` maps a table's key to its model), a rule across keys is named ``name``
    unless the rule names its setting."""
    try:
        return model(**data)
    except ValidationError as exc:
        err = exc.errors()[0]
        inner = (err.get("ctx") or {}).get("error")
        if isinstance(inner, ParameterError):
            raise inner from None
        if not err["loc"]:  # a rule across keys
            raise ParameterError(name, str(err["msg"]).removeprefix("Value error, ")) from None
        if err["type"] == "extra_forbidden":
            where = ".".join(str(p) for p in err["loc"])
            scope = (sections or {}).get(str(err["loc"][0]), model) if len(err["loc"]) > 1 else model
            raise ParameterError(where[:100], f"unknown key; valid keys: {', '.join(scope.model_fields)}") from None
        raise validation_message(exc) from None


class _ComposedSettingsModel:
    """``scenario.settings_model``: the settings class the scenario declares (a class attribute, a
    property or ``cached_property``, or an instance attribute) with the settings block of every
    registered controller composed in (:func:`~adaptarm.scenarios.controllers.compose_settings`), so
    that every user of ``settings_model`` (``Scenario.settings``, sweep specs, replays) knows a
    controller's own settings.  A data descriptor: it stays in front of what a ``cached_property``
    stores in the instance."""

    def __get__(self, instance: Any, owner: type | None = None) -> Any:
        from .controllers import compose_settings

        own = instance.__dict__.get("settings_model", _MISSING) if instance is not None else _MISSING
        if own is _MISSING:
            try:
                own = (owner or type(instance))._own_settings_model  # type: ignore[union-attr]
            except AttributeError:
                raise AttributeError("settings_model") from None
            if not isinstance(own, type) and hasattr(type(own), "__get__"):  # a property of the scenario
                if instance is None:
                    return own
                own = own.__get__(instance, owner)
        return compose_settings(own) if isinstance(own, type) else own

    def __set__(self, instance: Any, value: Any) -> None:
        instance.__dict__["settings_model"] = value

    def __delete__(self, instance: Any) -> None:
        instance.__dict__.pop("settings_model", None)


_MISSING = object()


class Scenario(ABC):
    """A named, fully specified study: settings model + how to build a run.

    ``settings_model`` is the class a subclass declares, with the settings of the registered
    controllers composed in (:class:`_ComposedSettingsModel`)."""

    name: ClassVar[str]
    description: ClassVar[str]
    settings_model: ClassVar[type[BaseModel]] = _ComposedSettingsModel()  # type: ignore[assignment]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("settings_model")
        if own is not None and not isinstance(own, _ComposedSettingsModel):  # the class the subclass declares
            cls._own_settings_model = own
            cls.settings_model = _ComposedSettingsModel()  # type: ignore[assignment]

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers this scenario runs: every registered one
        (:mod:`adaptarm.scenarios.controllers`)."""
        from .controllers import controller_names

        return controller_names()

    def settings(self, overrides: dict[str, Any] | None = None, *, check: bool = True) -> BaseModel:
        """Default settings with ``overrides`` applied; unknown keys list the valid ones.

        ``check`` (default): also build the run with every built-in controller (:meth:`check_settings`).
        Only a caller that has checked these very overrides already passes False (a sweep's workers,
        whose runs :meth:`adaptarm.sweeps.spec.Expansion.check_all` checked before any work)."""
        overrides = overrides or {}
        fixed = self.fixed_settings()
        valid = [k for k in self.settings_model.model_fields if k not in fixed]
        unknown = [k for k in overrides if k not in valid]
        if unknown:
            key = str(unknown[0])
            shown = key if len(key) <= 60 else key[:57] + "..."
            close = difflib.get_close_matches(key, valid, n=3, cutoff=0.6)
            hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            raise ParameterError(
                shown, f"unknown setting for scenario {self.name!r}{hint}; valid keys: {', '.join(valid)}"
            )
        defaults = self.default_settings()
        if "gamma_phi" in overrides:  # a Gamma the user gives applies to every law, unless one's own is given too
            defaults = {k: v for k, v in defaults.items()
                        if not (k.startswith("gamma_phi_") and k not in overrides)}
        settings = parse_model(self.settings_model, {**fixed, **defaults, **overrides}, "settings")
        if check:
            self.check_settings(settings)
        return settings

    # constructor argument -> the setting it comes from, where the names differ (QArm: amplitude_deg)
    parameter_aliases: ClassVar[dict[str, str]] = {}

    def check_settings(self, settings: BaseModel) -> None:
        """Build the run with each built-in controller (about 1 ms), so that every rule of the models,
        controllers and actuators is checked now, whichever controller runs: a gain only PAC uses
        is refused for a SAC run too.  Errors name the setting."""
        import warnings

        from .controllers import BUILT_IN

        gains = set(ControllerBlock.model_fields)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the run itself warns, once
            for name in BUILT_IN:
                try:
                    self.build(settings, name)
                except ParameterError as exc:
                    where = self.parameter_aliases.get(exc.parameter, exc.parameter)
                    why = f" (as {name} uses it)" if where in gains else ""
                    raise ParameterError(where, exc.message + why) from None
                except (ValueError, TypeError, ArithmeticError, IndexError) as exc:
                    raise ParameterError("settings", f"cannot build a {name} run: {type(exc).__name__}: "
                                                     f"{str(exc)[:200]}") from None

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
        names = self.controllers
        if controller not in names:
            raise ParameterError("controller", f"must be one of {', '.join(names)}, got {str(controller)[:60]!r}")

    def controller(self, name: str, model: KernelModel, settings: BaseModel) -> Controller:
        """The registered controller ``name`` for ``model`` (the one the controller knows)."""
        from .controllers import build_controller

        return build_controller(name, model, settings)

    def run(self, settings: BaseModel, controller: str, *, trace_divergence: bool = True) -> SimulationResult:
        """Simulate ``controller`` with ``settings``.

        With ``metrics_from`` set, ``meta["metrics_window"]`` records the window (``from``: the
        setting, ``start``: its time [s]) and the summary adds its metrics.  A run that diverges
        with a bounded effectiveness estimate is, with ``trace_divergence``, run again up to just
        before the divergence, to say when the estimate first left its bounds: the divergence is
        then raised as :class:`DivergedAfterLeavingBounds` when it had (sweeps switch this off: it
        costs a second run)."""
        setup = self.build(settings, controller)
        meta: dict[str, Any] = {"scenario": self.name, "settings": settings.model_dump(mode="json"),
                                "settings_hash": settings_hash(settings)}
        start = settings.metrics_start() if hasattr(settings, "metrics_start") else None  # type: ignore[attr-defined]
        if start is not None:
            meta["metrics_window"] = {"from": settings.metrics_from, "start": start}  # type: ignore[attr-defined]
        try:
            return simulate(
                setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0,
                setup.options, meta=meta, sensor=setup.sensor, limits=setup.limits,
            )
        except SimulationDiverged as exc:
            if not trace_divergence:
                raise
            left = _estimate_exits_before(setup, exc)
            if left is None or all(v is None for v in left["left_bounds_at"]):
                raise
            raise DivergedAfterLeavingBounds(exc, **left) from None


class DivergedAfterLeavingBounds(SimulationDiverged):
    """A run diverged after its effectiveness estimate had left its bounds: the time the guard tripped
    (``time``, ``signal``) and, per joint, when the estimate first left its bounds and first reached
    -1 (``left_bounds_at``, ``reached_minus_one_at``: a time [s] or None), at the resolution
    ``resolution_s`` of the recording."""

    def __init__(self, cause: SimulationDiverged, left_bounds_at: list[float | None],
                 reached_minus_one_at: list[float | None], resolution_s: float) -> None:
        super().__init__(cause.time, cause.signal, cause.value, cause.bound)
        self.left_bounds_at = left_bounds_at
        self.reached_minus_one_at = reached_minus_one_at
        self.resolution_s = resolution_s
        first = min(v for v in left_bounds_at if v is not None)
        minus = [v for v in reached_minus_one_at if v is not None]
        note = f"; its effectiveness estimate had left its bounds at t = {first:.6g} s"
        if minus:
            note += f" and reached -1 at t = {min(minus):.6g} s"
        self.args = (str(cause) + note + f" (a rerun recorded every {resolution_s:g} s)",)

    def __reduce__(self) -> Any:  # picklable (process pools): rebuilt from its parts
        return (_rebuild_diverged, (type(self), self.time, self.signal, self.value, self.bound, self.left_bounds_at,
                                    self.reached_minus_one_at, self.resolution_s))


def _rebuild_diverged(kind: type[DivergedAfterLeavingBounds], time: float, signal: str, value: float, bound: float,
                      left: list[float | None], minus: list[float | None], resolution: float) -> DivergedAfterLeavingBounds:
    return kind(SimulationDiverged(time, signal, value, bound), left, minus, resolution)


def _estimate_exits_before(setup: Setup, exc: SimulationDiverged) -> dict[str, Any] | None:
    """The same run again up to the last sample a little before it diverged, and when its bounded
    effectiveness estimate first left its bounds (None: no bounded estimate, or too short a run)."""
    import math
    import warnings

    controller = setup.controller
    if not controller.n_delta or getattr(controller, "lower", None) is None:
        return None
    options = setup.options
    period = options.period
    for fraction in (0.999, 0.5):  # just before the trip; if that diverges too, half-way
        samples = math.floor(exc.time * fraction / period)
        if samples < 2:
            return None
        result = None
        # every controller sample recorded (the time to a period), unless that trace would not fit in memory
        for recording in ({"record_every": 1, "record_dt": None}, {}):
            short = options.model_copy(update={"t_final": samples * period, **recording})
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # the short run's result is not trustworthy either: the point
                    result = simulate(setup.model, controller, setup.trajectory, setup.effectiveness, setup.q0,
                                      setup.dq0, short, sensor=setup.sensor, limits=setup.limits)
                break
            except ParameterError:  # the full-rate trace is too large: the run's own recording
                continue
            except SimulationDiverged:
                break
        if result is None:
            continue
        exits = result.estimate_exits()
        if exits is None:
            return None
        return {**exits, "resolution_s": float(result.t[1] - result.t[0])}
    return None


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
