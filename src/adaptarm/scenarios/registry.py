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
        raise ParameterError("scenario", f"unknown scenario {str(name)[:80]!r}; available: {', '.join(SCENARIOS)}") from None
