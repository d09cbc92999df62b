"""The scenario registry, and plugins: user scenarios and controllers without editing adaptarm.

A package makes its scenarios and controllers appear in ``adaptarm run``, ``verify``, ``scenarios``,
sweeps and reports by declaring entry points (``pyproject.toml``)::

    [project.entry-points."adaptarm.scenarios"]
    my-arm = "my_package.scenarios:MyArmScenario"     # a Scenario subclass, an instance, or a
                                                      # callable returning one or a list of them
    [project.entry-points."adaptarm.controllers"]
    my-law = "my_package.laws:build_my_law"           # factory(model, settings) -> Controller; its
                                                      # attribute ``settings``: the law's own settings
                                                      # block, if it has gains of its own

or, in a script, by calling :func:`register_scenario` and
:func:`~adaptarm.scenarios.controllers.register_controller`.  A plugin that fails to load is
skipped with a warning naming it; it never breaks the built-in scenarios.
"""

from __future__ import annotations

import difflib
import re
import warnings
from importlib.metadata import entry_points
from typing import Any

from ..errors import ParameterError

SCENARIOS: dict[str, Any] = {}  # name -> Scenario, the built-in ones registered by adaptarm.scenarios
BUILT_IN: set[str] = set()  # their names: never replaced by a plugin or a script
_LOADED = False


class PluginWarning(UserWarning):
    """An entry-point plugin could not be loaded (it is skipped)."""


def register_scenario(scenario: Any, *, replace: bool = False, built_in: bool = False) -> None:
    """Make ``scenario`` (a :class:`~adaptarm.scenarios.base.Scenario` instance or subclass) available
    by its name.  A built-in scenario's name cannot be taken: ``reproduce`` and the thesis's studies
    always run adaptarm's own."""
    from .base import Scenario

    if isinstance(scenario, type) and issubclass(scenario, Scenario):
        scenario = scenario()
    if not isinstance(scenario, Scenario):
        raise ParameterError("scenario", f"must be a Scenario (instance or subclass), got {type(scenario).__name__}")
    name = getattr(scenario, "name", None)
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise ParameterError("scenario", f"a scenario needs a name without spaces, got {name!r}")
    if name in BUILT_IN:
        raise ParameterError("scenario", f"{name!r} is a built-in scenario and cannot be replaced; choose another name")
    if name in SCENARIOS and not replace and SCENARIOS[name] is not scenario:
        raise ParameterError("scenario", f"scenario {name!r} is already registered (pass replace=True to replace it)")
    SCENARIOS[name] = scenario
    if built_in:
        BUILT_IN.add(name)


def unregister_scenario(name: str) -> None:
    """Remove a scenario registered by a plugin or a script (the built-in ones stay)."""
    if name in BUILT_IN:
        raise ParameterError("scenario", f"{name!r} is a built-in scenario")
    SCENARIOS.pop(name, None)


def load_plugins(force: bool = False) -> None:
    """Load the ``adaptarm.scenarios`` and ``adaptarm.controllers`` entry points (once per process)."""
    global _LOADED
    if _LOADED and not force:
        return
    _LOADED = True
    from .controllers import register_controller

    for ep in entry_points(group="adaptarm.scenarios"):
        try:
            obj = ep.load()
            made = obj() if callable(obj) and not _is_scenario_class(obj) else obj
            for scenario in made if isinstance(made, (list, tuple)) else [made]:
                register_scenario(scenario, replace=True)
        except Exception as exc:  # noqa: BLE001 - a broken plugin is skipped, loudly
            warnings.warn(f"scenario plugin {ep.name!r} ({ep.value}) not loaded: {type(exc).__name__}: {exc}",
                          PluginWarning, stacklevel=2)
    for ep in entry_points(group="adaptarm.controllers"):
        try:
            register_controller(ep.name, ep.load(), replace=True)
        except Exception as exc:  # noqa: BLE001
            warnings.warn(f"controller plugin {ep.name!r} ({ep.value}) not loaded: {type(exc).__name__}: {exc}",
                          PluginWarning, stacklevel=2)


def _is_scenario_class(obj: Any) -> bool:
    from .base import Scenario

    return isinstance(obj, type) and issubclass(obj, Scenario)


def all_scenarios() -> dict[str, Any]:
    """Every registered scenario by name (plugins included)."""
    load_plugins()
    return dict(SCENARIOS)


URDF_PREFIX = "urdf:"


def get_scenario(name: str) -> Any:
    """The registered scenario called ``name``; ``urdf:PATH`` is the thesis's study on the arm of a
    URDF file (every movable joint; :func:`~adaptarm.scenarios.urdf_arm.urdf_file_scenario`)."""
    load_plugins()
    if isinstance(name, str) and name.startswith(URDF_PREFIX) and name not in SCENARIOS:
        from .urdf_arm import urdf_file_scenario

        return urdf_file_scenario(name[len(URDF_PREFIX):])
    try:
        return SCENARIOS[name]
    except (KeyError, TypeError):
        close = difflib.get_close_matches(str(name), list(SCENARIOS), n=3, cutoff=0.6)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        raise ParameterError("scenario", f"unknown scenario {str(name)[:80]!r}{hint}; available: {', '.join(SCENARIOS)}") from None


# -- what ``adaptarm scenarios`` prints ---------------------------------------------------------------

# What a setting means, for the shared and built-in settings whose field declares no description of
# its own (a field's own ``description`` always wins): ``(description, unit, rule)``; the rule is one
# a validator checks (ranges declared on the field are read from it).
SETTING_NOTES: dict[str, tuple[str, str, str]] = {
    "mode": ("sampled: the controller runs every 1/rate_hz s with its torque held, as on hardware; continuous: "
             "controller and adaptation inside the ODE (the theory's setting)", "", ""),
    "method": ("solver of the continuous mode (scipy's solve_ivp)", "", ""),
    "rtol": ("relative tolerance of the continuous mode's solver", "", ""),
    "atol": ("absolute tolerance of the continuous mode's solver", "", ""),
    "engine": ("compiled: the numba loop; python: the reference loop; auto: compiled where every component "
               "supports it (the run says why not)", "", ""),
    "t_final": ("", "", "t_final * rate_hz in [1, 5e7] samples"),
    "delta": ("", "", "> -1 on every joint"),
    "delta_after": ("", "", "> -1 on every joint; with t_fault"),
    "t_fault": ("", "", "<= t_final; with delta_after"),
    "delta_min": ("", "", "> -1 and < delta_max on every joint"),
    "delta_hat0": ("", "", "within [delta_min, delta_max]"),
    "gamma_phi_sac": ("Gamma of SAC only (null: gamma_phi)", "", ""),
    "gamma_phi_bac": ("Gamma of BAC only (null: gamma_phi)", "", ""),
    "gamma_phi_pac": ("Gamma of PAC only (null: gamma_phi)", "", ""),
    "phi_hat0": ("initial parameter estimate: 'true' (the nominal parameters), 'zero', or one number per model "
                 "parameter", "", ""),
    "update_sign": ("signs of the effectiveness update laws (3.33)-(3.34): 'proof' (what the Lyapunov proof "
                    "needs) or 'as_printed' (the thesis's print)", "", ""),
    "strict": ("a violated gain condition (3.37) is an error instead of a warning", "", ""),
    "p1": ("inertia parameter p1 of the two-link arm", "kg m^2", ""),
    "p2": ("inertia parameter p2 of the two-link arm (the thesis prints 0.193, the literature 0.196)", "kg m^2", ""),
    "p3": ("inertia parameter p3 of the two-link arm", "kg m^2", ""),
    "fd1": ("viscous friction of joint 1", "N m s", ""),
    "fd2": ("viscous friction of joint 2", "N m s", ""),
    "q0": ("initial joint angles", "rad", ""),
    "dq0": ("initial joint velocities", "rad/s", ""),
    "amplitude": ("amplitude of each joint's reference sine (4.1)", "rad", ""),
    "omega": ("frequency of the reference sine", "rad/s", ""),
    "c": ("smooth start of the reference, 1 - exp(-c t^3)", "1/s^3", ""),
    "fidelity": ("how much of the real arm the plant models: ideal < friction < motor < sensing < limits < "
                 "hardware (each adds to the one before)", "", ""),
    "m_L": ("point load at the end effector", "kg", ""),
    "q0_deg": ("initial joint angles (shoulder, elbow)", "deg", ""),
    "friction_width": ("velocity width of the smooth (tanh) Coulomb friction", "rad/s", ""),
    "pwm_limit": ("PWM saturation, as a fraction of full duty", "", ""),
    "pwm_rate": ("PWM rate limit", "1/s", ""),
    "pwm_scale": ("per-joint factor on the torque-to-PWM law (2.10)", "", ""),
    "servos": ("servos per joint, sharing its torque (the shoulder has two)", "", ""),
    "back_emf": ("the motors' back-EMF", "", ""),
    "amplitude_deg": ("amplitude of each joint's reference sine (shoulder, elbow)", "deg", ""),
    "regressor": ("the controller's regressor: 'derived' (ours) or 'as_printed' (the thesis's (3.7)-(3.11))", "", ""),
}

_UNIT_IN_TEXT = re.compile(r"\s*\[([^\[\]]+)\]")
_UNIT_SUFFIX = {"_deg": "deg", "_hz": "Hz", "_rpm": "rpm", "_a": "A", "_c": "deg C", "_s": "s"}
_GROUPS = {"SimulationBlock": "simulation", "EffectivenessBlock": "effectiveness (true delta, step fault)",
           "ControllerBlock": "controller gains"}


def _number(value: float) -> str:
    return f"{value:g}"


def _bounds(metadata: Any) -> dict[str, float]:
    """The numeric bounds (``gt``, ``ge``, ``lt``, ``le``) among pydantic constraints."""
    found: dict[str, float] = {}
    for item in metadata or ():
        for key in ("gt", "ge", "lt", "le"):
            value = getattr(item, key, None)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                found[key] = float(value)
    return found


def _lengths(metadata: Any) -> tuple[int | None, int | None]:
    low = next((m.min_length for m in metadata or () if getattr(m, "min_length", None) is not None), None)
    high = next((m.max_length for m in metadata or () if getattr(m, "max_length", None) is not None), None)
    return low, high


def _interval(bounds: dict[str, float]) -> str:
    """``> 0``, ``in (0, 1]``, or "" for no bound."""
    low = ("gt", bounds["gt"]) if "gt" in bounds else ("ge", bounds["ge"]) if "ge" in bounds else None
    high = ("lt", bounds["lt"]) if "lt" in bounds else ("le", bounds["le"]) if "le" in bounds else None
    if low and high:
        return (f"in {'(' if low[0] == 'gt' else '['}{_number(low[1])}, {_number(high[1])}"
                f"{')' if high[0] == 'lt' else ']'}")
    if low:
        return f"{'>' if low[0] == 'gt' else '>='} {_number(low[1])}"
    if high:
        return f"{'<' if high[0] == 'lt' else '<='} {_number(high[1])}"
    return ""


def _tighter(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    """The stricter of two sets of bounds, side by side."""
    out = dict(a)
    for key, value in b.items():
        if key in ("gt", "ge"):
            current = out.get("gt", out.get("ge"))
            if current is None or value > current or (value == current and key == "gt"):
                out.pop("gt", None)
                out.pop("ge", None)
                out[key] = value
        else:
            current = out.get("lt", out.get("le"))
            if current is None or value < current or (value == current and key == "lt"):
                out.pop("lt", None)
                out.pop("le", None)
                out[key] = value
    return out


def _kind(annotation: Any, bounds: dict[str, float], lengths: tuple[int | None, int | None]) -> tuple[str, dict[str, Any]]:
    """A type in words (``number > 0``, ``list of 2 numbers``, ``'a' or 'b'``) and its parts as data."""
    import types
    import typing

    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        inner = args[0]
        extra: dict[str, float] = {}
        for meta in args[1:]:
            extra.update(_bounds([meta]))
            extra.update(_bounds(getattr(meta, "metadata", ())))
        return _kind(inner, {**bounds, **extra}, lengths)
    if origin in (typing.Union, types.UnionType):
        parts = [_kind(arg, bounds, lengths) for arg in args if arg is not type(None)]
        nullable = any(arg is type(None) for arg in args)
        words = " or ".join(p[0] for p in parts) + (", or null" if nullable else "")
        data: dict[str, Any] = {"one_of": [p[1] for p in parts]} if len(parts) > 1 else dict(parts[0][1])
        if nullable:
            data["nullable"] = True
        return words, data
    if origin is typing.Literal:
        return " or ".join(repr(a) for a in args), {"type": "choice", "choices": list(args)}
    if origin is list:
        (item,) = args or (Any,)
        words, data = _kind(item, {}, (None, None))
        low, high = lengths
        count = f"{low} " if low is not None and low == high else ""
        if low is not None and high is not None and low != high:
            count = f"{low} to {high} "
        plural = words.replace("number", "numbers", 1) if words.startswith("number") else words
        out: dict[str, Any] = {"type": "list", "items": data}
        if low is not None:
            out["min_length"] = low
        if high is not None:
            out["max_length"] = high
        return f"list of {count}{plural}", out
    if origin is dict:
        return "table of names to numbers", {"type": "table"}
    if annotation is bool:
        return "true or false", {"type": "bool"}
    if annotation in (int, float):
        name = "whole number" if annotation is int else "number"
        interval = _interval(bounds)
        return (f"{name} {interval}".strip(), {"type": "int" if annotation is int else "number", **bounds})
    if annotation is str:
        return "text", {"type": "text"}
    return str(annotation), {"type": str(annotation)}


def _group(model: type, name: str) -> str:
    """Which block declares setting ``name``: simulation, effectiveness, controller gains, a controller's
    own block, or the scenario's own (plant, trajectory)."""
    from .controllers import _SETTINGS

    owners = {block: controller for controller, block in _SETTINGS.items()}
    for cls in model.__mro__:
        if name in cls.__dict__.get("__annotations__", {}):
            if cls in owners:
                return f"controller {owners[cls]}"
            return _GROUPS.get(cls.__name__, "scenario (plant, trajectory, actuators)")
    return "scenario (plant, trajectory, actuators)"


def describe_settings(scenario: Any) -> list[dict[str, Any]]:
    """Every setting of ``scenario`` a user may set, as data: ``name``, ``default`` (JSON), ``kind`` (the type
    and range in words), ``range`` (the same as data), ``unit`` ("" when none), ``description``, ``per``
    (``"joint"``, ``"parameter"`` or None: one number for all or one each), ``rule`` (a rule across settings
    a validator checks, or "") and ``group`` (the block that declares it).

    Ranges are those the settings model declares, with the tighter ones of
    :class:`~adaptarm.simulation.options.SimulationOptions` for the simulation settings.

    Raises
    ------
    ParameterError
        The scenario's defaults cannot be built (e.g. a URDF arm without Pinocchio).
    """
    from ..simulation.options import SimulationOptions
    from .blocks import PerJoint, PerParameter, SimulationBlock

    model = scenario.settings_model
    defaults = scenario.settings().model_dump(mode="json")
    fixed = scenario.fixed_settings()
    n_joints, n_parameters = getattr(model, "n_joints", None), getattr(model, "n_parameters", None)
    rows = []
    for name, info in model.model_fields.items():
        if name in fixed:
            continue
        bounds = _bounds(info.metadata)
        if issubclass(model, SimulationBlock) and name in SimulationOptions.model_fields:
            bounds = _tighter(bounds, _bounds(SimulationOptions.model_fields[name].metadata))
        kind, data = _kind(info.annotation, bounds, _lengths(info.metadata))
        per = ("joint" if any(isinstance(m, PerJoint) for m in info.metadata) else
               "parameter" if any(isinstance(m, PerParameter) for m in info.metadata) else None)
        if per is not None:  # "number > 0 or list of numbers > 0" said once
            count = n_joints if per == "joint" else n_parameters
            scalar = kind.split(" or ")[0]
            kind = f"{scalar}, or {count} of them " + ("(joint 1 first)" if per == "joint" else "(one per model parameter)") + \
                (", or null" if kind.endswith(", or null") else "")
        note_text, note_unit, rule = SETTING_NOTES.get(name, ("", "", ""))
        text = info.description or note_text
        match = _UNIT_IN_TEXT.search(text)
        unit = match.group(1) if match else note_unit
        if not unit:
            unit = next((u for suffix, u in _UNIT_SUFFIX.items() if name.endswith(suffix)), "")
        if match:  # the unit has its own column
            text = (text[: match.start()] + text[match.end():]).strip() or note_text
        rows.append({"name": name, "default": defaults.get(name), "kind": kind, "range": data, "unit": unit,
                     "description": text, "per": per, "rule": rule, "group": _group(model, name)})
    return rows


def describe_scenario(scenario: Any) -> dict[str, Any]:
    """One scenario as data: ``name``, ``description``, ``joints`` and ``parameters`` (of the controller's
    model; None when its arm cannot be read), ``controllers``, ``available`` (False, with ``reason``, for a
    scenario that cannot be built here, e.g. a URDF arm without Pinocchio)."""
    out: dict[str, Any] = {"name": scenario.name, "description": scenario.description, "joints": None,
                           "parameters": None, "controllers": list(scenario.controllers), "available": True}
    try:
        model = scenario.settings_model
        out["joints"], out["parameters"] = getattr(model, "n_joints", None), getattr(model, "n_parameters", None)
    except ParameterError as exc:
        out.update(available=False, reason=exc.message)
    return out
