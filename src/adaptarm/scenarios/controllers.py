"""The controller registry: how a scenario builds the controller it is asked for.

A factory takes the model the controller knows (the nominal one) and the scenario's settings (which
embed :class:`~adaptarm.scenarios.blocks.ControllerBlock`) and returns a
:class:`~adaptarm.laws.controllers.Controller`.  Every registered controller is available in every
scenario, in ``adaptarm run``, ``verify``, sweeps and reports.  Register your own with
:func:`register_controller`, or from an installed package through the ``adaptarm.controllers``
entry-point group (:mod:`adaptarm.scenarios.registry`).

A controller with gains of its own declares them as a settings block, a
:class:`~adaptarm.scenarios.blocks.SettingsBlock` subclass with the field types of the built-in blocks
(``PositiveVector``, ``NonNegative``, ...), given as ``register_controller(name, factory,
settings=Block)`` or carried by the factory as its attribute ``settings`` (how an entry point gives
it).  The block is composed into every scenario's settings (``scenario.settings_model``,
:func:`compose_settings`), so its keys work in ``--set``, sweep specs, ``verify``, ``summary.json``
and reports with the built-in rules (unknown keys list the valid ones; booleans, strings, NaN and
out-of-range values are refused naming the key), and the factory reads them from the settings it
receives (``s.ki``).

Policies:

- *Clashes.*  A block's setting may not take the name of a built-in setting (the shared blocks' and
  the built-in scenarios' own: ``kr``, ``t_final``, ``omega``, ...) nor of an attribute of the
  settings (``per_joint``, ``model_dump``): :func:`register_controller` refuses it, naming both,
  unless it is the very same definition (type, range, default).  Two controllers may share a setting
  (``ki`` of two integral laws) on the same terms; a different definition is refused naming the
  controller that has it.  A plugin scenario whose own settings declare the name differently is
  refused when its settings are composed.
- *Controllers not selected.*  Like the built-in gains, a block's settings are validated whichever
  controller runs (``--set ki=-1`` is refused for a PAC run too): they are part of every scenario's
  settings, and only the controller that declares them reads them.  Rules that live only in the
  factory or the law's constructor (not declared in the block) are checked when that controller is
  built.

Examples
--------
>>> from adaptarm.laws import PD
>>> from adaptarm.scenarios import register_controller, get_scenario
>>> register_controller("pd-soft", lambda model, s: PD(model, kp=5.0, kd=2.0), replace=True)
>>> scenario = get_scenario("thesis-ch4")
>>> "pd-soft" in scenario.controllers
True
>>> unregister_controller("pd-soft")

A controller with a gain of its own:

>>> from pydantic import Field
>>> from adaptarm.scenarios.blocks import PositiveVector, SettingsBlock
>>> class SoftPDSettings(SettingsBlock):
...     kp_soft: PositiveVector = Field(5.0, description="the soft PD's proportional gain")
>>> register_controller("pd-soft", lambda model, s: PD(model, kp=s.kp_soft, kd=2.0), settings=SoftPDSettings)
>>> scenario.settings({"kp_soft": 7.0}).kp_soft
7.0
>>> unregister_controller("pd-soft")
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from ..errors import ParameterError
from ..laws.controllers import BAC, PAC, PD, SAC, ComputedTorque, Controller
from .blocks import SettingsBlock

ControllerFactory = Callable[[Any, Any], Controller]
BUILT_IN = ("sac", "bac", "pac", "pd", "ct")


def adaptive_gains(model: Any, settings: Any, law: str = "sac") -> dict[str, Any]:
    """SAC's keyword arguments from a scenario's settings (``phi_hat0`` ``"true"``/``"zero"`` resolved
    on ``model``, Gamma of ``law``): what a factory of a law built on SAC passes on, e.g.
    ``SACIntegral(model, ki=s.ki, **adaptive_gains(model, s))``."""
    s = settings
    phi0 = {"true": model.parameters, "zero": np.zeros(model.n_parameters)}.get(s.phi_hat0, s.phi_hat0) \
        if isinstance(s.phi_hat0, str) else s.phi_hat0
    return dict(kr=s.kr, mu=s.mu, kn=s.kn, rho=s.rho, zeta=s.zeta, gamma_phi=s.gamma_phi_for(law), phi_hat0=phi0,
                strict=s.strict)


def estimator_gains(model: Any, settings: Any, law: str = "bac") -> dict[str, Any]:
    """BAC's keyword arguments (SAC's and the effectiveness estimator's) from a scenario's settings."""
    s = settings
    return dict(gamma_delta=s.gamma_delta, delta_min=s.delta_min, delta_max=s.delta_max, delta_hat0=s.delta_hat0,
                update_sign=s.update_sign, **adaptive_gains(model, s, law))


def _adaptive_gains(name: str, model: Any, s: Any) -> dict[str, Any]:
    return adaptive_gains(model, s, name)


def _estimator_gains(name: str, model: Any, s: Any) -> dict[str, Any]:
    return estimator_gains(model, s, name)


_FACTORIES: dict[str, ControllerFactory] = {
    "sac": lambda model, s: SAC(model, **_adaptive_gains("sac", model, s)),
    "bac": lambda model, s: BAC(model, **_estimator_gains("bac", model, s)),
    "pac": lambda model, s: PAC(model, epsilon=s.epsilon, **_estimator_gains("pac", model, s)),
    "pd": lambda model, s: PD(model, kp=s.kp, kd=s.kd),
    "ct": lambda model, s: ComputedTorque(model, kp=s.kp, kd=s.kd),
}


_SETTINGS: dict[str, type[SettingsBlock]] = {}  # controller -> its own settings block


def register_controller(name: str, factory: ControllerFactory, *, settings: type[SettingsBlock] | None = None,
                        replace: bool = False) -> None:
    """Make ``factory(model, settings) -> Controller`` available as controller ``name`` everywhere.

    ``settings`` is the controller's own settings block (a :class:`SettingsBlock` subclass; default:
    the factory's attribute ``settings`` where it is one): its fields become settings of every
    scenario, validated as the built-in ones, and the factory reads them (``s.ki``).

    Raises
    ------
    ParameterError
        ``name`` is not a lower-case identifier (letters, digits, ``-``, ``_``), is taken (unless
        ``replace``), ``factory`` is not callable, ``settings`` is not a SettingsBlock subclass, or
        one of its settings clashes with a built-in setting or another controller's (module
        docstring: a name may be shared only with the same definition).
    """
    if not (isinstance(name, str) and name and name[0].isalpha() and all(c.isalnum() or c in "-_" for c in name)
            and name == name.lower()):
        raise ParameterError("name", f"a controller name is a lower-case identifier (letters, digits, - and _), got {name!r}")
    if not callable(factory):
        raise ParameterError("factory", f"must be callable as factory(model, settings), got {factory!r}")
    if name in BUILT_IN:
        raise ParameterError("name", f"{name!r} is a built-in controller and cannot be replaced")
    if name in _FACTORIES and not replace:
        raise ParameterError("name", f"controller {name!r} is already registered (pass replace=True to replace it)")
    if settings is None:
        carried = getattr(factory, "settings", None)
        settings = carried if isinstance(carried, type) else None  # a class attribute; a method is not a block
    if settings is not None:
        _check_block(name, settings)
    _FACTORIES[name] = factory
    if settings is None:
        _SETTINGS.pop(name, None)
    else:
        _SETTINGS[name] = settings


def unregister_controller(name: str) -> None:
    """Remove a controller registered with :func:`register_controller` (and its settings)."""
    if name in BUILT_IN:
        raise ParameterError("name", f"{name!r} is a built-in controller")
    _FACTORIES.pop(name, None)
    _SETTINGS.pop(name, None)


def controller_settings(name: str) -> type[SettingsBlock] | None:
    """The settings block controller ``name`` declares (None: it reads the shared blocks only)."""
    from .registry import load_plugins

    load_plugins()
    return _SETTINGS.get(name)


def settings_blocks() -> tuple[type[SettingsBlock], ...]:
    """The settings blocks of the registered controllers, each once, in the order of registration."""
    from .registry import load_plugins

    load_plugins()
    return tuple(dict.fromkeys(_SETTINGS.values()))


def _built_in_settings() -> tuple[type[BaseModel], ...]:
    from .qarm_ch5 import QArmSettings
    from .thesis_ch4 import ThesisCh4Settings
    from .urdf_arm import UrdfArmSettings

    return ThesisCh4Settings, QArmSettings, UrdfArmSettings


def same_definition(a: FieldInfo, b: FieldInfo) -> bool:
    """Whether two settings are declared alike: type, constraints and markers, default."""
    if a is b:
        return True
    try:
        return bool(a.annotation == b.annotation and list(a.metadata) == list(b.metadata)
                    and a.default_factory is b.default_factory and type(a.default) is type(b.default)
                    and a.default == b.default)
    except Exception:  # noqa: BLE001 - defaults that do not compare (arrays): not the same
        return False


def _check_block(name: str, block: Any) -> None:
    """``block`` is a SettingsBlock subclass whose settings clash with no built-in setting, no attribute of
    the settings and no other controller's setting of another definition."""
    if not (isinstance(block, type) and issubclass(block, SettingsBlock)):
        raise ParameterError("settings", f"the settings of controller {name!r} must be a SettingsBlock subclass "
                                         "(adaptarm.scenarios.blocks), whose fields use the built-in blocks' types "
                                         f"(PositiveVector, NonNegative, ...), got {block!r}")
    built_in = _built_in_settings()
    for key, info in block.model_fields.items():
        for model in built_in:
            other = model.model_fields.get(key)
            if other is not None and not same_definition(info, other):
                raise ParameterError("settings", f"setting {key!r} of controller {name!r} clashes with the built-in "
                                                 f"setting {key!r} of {model.__name__} (another definition): choose "
                                                 "another name, or declare it exactly as the built-in one")
            if other is None and key in dir(model):
                raise ParameterError("settings", f"setting {key!r} of controller {name!r} would hide the settings' "
                                                 f"attribute {key!r} ({model.__name__}.{key}): choose another name")
        for controller, theirs in _SETTINGS.items():
            other = theirs.model_fields.get(key)
            if controller != name and other is not None and not same_definition(info, other):
                raise ParameterError("settings", f"setting {key!r} of controller {name!r} clashes with setting {key!r} "
                                                 f"of controller {controller!r} (another definition): choose another "
                                                 "name, or declare it alike (the same type, range and default) to "
                                                 "share it")


_COMPOSED: dict[tuple[type[BaseModel], tuple[type[SettingsBlock], ...]], type[BaseModel]] = {}


def compose_settings(model: type[BaseModel]) -> type[BaseModel]:
    """``model`` (a scenario's own settings class) with the settings block of every registered controller
    composed in: a subclass of ``model`` and of each block, so that its fields, ranges and rules are
    validated with the scenario's.  ``model`` itself while no registered controller declares settings.

    Raises
    ------
    ParameterError
        ``model`` declares one of a block's settings with another definition (a plugin scenario).
    """
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        return model
    blocks = tuple(b for b in settings_blocks() if not issubclass(model, b))
    return _composed(model, blocks) if blocks else model


def _composed(model: type[BaseModel], blocks: tuple[type[SettingsBlock], ...]) -> type[BaseModel]:
    key = (model, blocks)
    composed = _COMPOSED.get(key)
    if composed is not None:
        return composed
    for block in blocks:
        for field, info in block.model_fields.items():
            own = model.model_fields.get(field)
            if own is not None and not same_definition(info, own):
                owner = next((c for c, b in _SETTINGS.items() if b is block), block.__name__)
                raise ParameterError(field, f"is a setting of {model.__name__} and, with another definition, of "
                                            f"controller {owner!r}: rename one of them")
    # the blocks first among the bases, so that their fields come after the scenario's (pydantic orders
    # fields from the last base); the scenario's joint and parameter counts, whatever a block says; pickled
    # as the same composition (its name is the scenario's class, which is another class)
    namespace: dict[str, Any] = {"__module__": model.__module__, "__qualname__": model.__qualname__,
                                 "__doc__": model.__doc__,
                                 "__reduce__": lambda self: (_unpickle, (model, blocks, self.__getstate__()))}
    namespace.update({k: getattr(model, k) for k in ("n_joints", "n_parameters") if hasattr(model, k)})
    composed = type(model.__name__, (*blocks, model), namespace)
    if len(_COMPOSED) > 256:  # scenarios made on the fly (urdf:PATH, edited files): keep it bounded
        _COMPOSED.clear()
    _COMPOSED[key] = composed
    return composed


def _unpickle(model: type[BaseModel], blocks: tuple[type[SettingsBlock], ...], state: Any) -> BaseModel:
    cls = _composed(model, blocks)
    obj = cls.__new__(cls)
    obj.__setstate__(state)
    return obj


def controller_names() -> tuple[str, ...]:
    """Every registered controller, the built-in ones first."""
    from .registry import load_plugins

    load_plugins()
    return tuple(_FACTORIES)


def build_controller(name: str, model: Any, settings: Any) -> Controller:
    """The controller ``name`` for ``model`` with the gains of ``settings``."""
    names = controller_names()
    if name not in names:
        raise ParameterError("controller", f"must be one of {', '.join(names)}, got {name!r}")
    ctrl = _FACTORIES[name](model, settings)
    if not isinstance(ctrl, Controller):
        raise ParameterError("controller", f"the factory of {name!r} returned {type(ctrl).__name__}, not a Controller")
    return ctrl
