"""The controller registry: how a scenario builds the controller it is asked for.

A factory takes the model the controller knows (the nominal one) and the scenario's settings (which
embed :class:`~adaptarm.scenarios.blocks.ControllerBlock`) and returns a
:class:`~adaptarm.laws.controllers.Controller`.  Every registered controller is available in every
scenario, in ``adaptarm run``, ``verify``, sweeps and reports.  Register your own with
:func:`register_controller`, or from an installed package through the ``adaptarm.controllers``
entry-point group (:mod:`adaptarm.scenarios.registry`).

Examples
--------
>>> from adaptarm.laws import PD
>>> from adaptarm.scenarios import register_controller, get_scenario
>>> register_controller("pd-soft", lambda model, s: PD(model, kp=5.0, kd=2.0), replace=True)
>>> scenario = get_scenario("thesis-ch4")
>>> "pd-soft" in scenario.controllers
True
>>> unregister_controller("pd-soft")
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..laws.controllers import BAC, PAC, PD, SAC, ComputedTorque, Controller

ControllerFactory = Callable[[Any, Any], Controller]
BUILT_IN = ("sac", "bac", "pac", "pd", "ct")


def _adaptive_gains(name: str, model: Any, s: Any) -> dict[str, Any]:
    phi0 = {"true": model.parameters, "zero": np.zeros(model.n_parameters)}.get(s.phi_hat0, s.phi_hat0) \
        if isinstance(s.phi_hat0, str) else s.phi_hat0
    return dict(kr=s.kr, mu=s.mu, kn=s.kn, rho=s.rho, zeta=s.zeta, gamma_phi=s.gamma_phi_for(name), phi_hat0=phi0,
                strict=s.strict)


def _estimator_gains(name: str, model: Any, s: Any) -> dict[str, Any]:
    return dict(gamma_delta=s.gamma_delta, delta_min=s.delta_min, delta_max=s.delta_max, delta_hat0=s.delta_hat0,
                update_sign=s.update_sign, **_adaptive_gains(name, model, s))


_FACTORIES: dict[str, ControllerFactory] = {
    "sac": lambda model, s: SAC(model, **_adaptive_gains("sac", model, s)),
    "bac": lambda model, s: BAC(model, **_estimator_gains("bac", model, s)),
    "pac": lambda model, s: PAC(model, epsilon=s.epsilon, **_estimator_gains("pac", model, s)),
    "pd": lambda model, s: PD(model, kp=s.kp, kd=s.kd),
    "ct": lambda model, s: ComputedTorque(model, kp=s.kp, kd=s.kd),
}


def register_controller(name: str, factory: ControllerFactory, *, replace: bool = False) -> None:
    """Make ``factory(model, settings) -> Controller`` available as controller ``name`` everywhere.

    Raises
    ------
    ParameterError
        ``name`` is not a lower-case identifier (letters, digits, ``-``, ``_``), is taken (unless
        ``replace``), or ``factory`` is not callable.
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
    _FACTORIES[name] = factory


def unregister_controller(name: str) -> None:
    """Remove a controller registered with :func:`register_controller`."""
    if name in BUILT_IN:
        raise ParameterError("name", f"{name!r} is a built-in controller")
    _FACTORIES.pop(name, None)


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
