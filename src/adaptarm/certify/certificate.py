"""A certificate: the region, every premise with its bound, margin and status, and what it was made from.

:func:`certify` decides the premises of :mod:`adaptarm.certify.premises` and the bound of
:mod:`adaptarm.certify.bound` for one scenario, law and gains over one region; :class:`Certificate`
holds the answer, writes it as ``certificate.json`` (atomically) and reads it back, refusing a file
that is not one.

The verdict is ``"certified"`` only when every required premise is ``"certified"`` (or ``"not
applicable"``); otherwise it is ``"not certified"`` and :attr:`Certificate.open_premises` says which
premises fail, are undecided or are only sampled.
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .._io import atomic_write_text, dumps_strict, loads_json_text, read_regular_bytes
from ..errors import ParameterError
from . import premises as P
from .bound import RatioBound, ratio_bound
from .region import KEYS, Region, region_from_scenario

FORMAT = "adaptarm-certificate/1"
MAX_CERTIFICATE_BYTES = 4 * 1024 * 1024
# Settings whose change leaves a certificate valid: how a run is computed and recorded, and where it starts
# (the premises are over the region, whatever the initial state and estimates; verify checks the run stays inside).
RUN_ONLY_SETTINGS = ("t_final", "engine", "record_dt", "record_every", "method", "rtol", "atol", "metrics_from",
                     "state_bound", "substeps", "strict", "q0", "dq0", "phi_hat0", "delta_hat0")


def versions() -> dict[str, str]:
    """The versions a certificate was computed with."""
    import flint
    import numpy as np
    import scipy

    from .. import __version__

    return {"adaptarm": __version__, "python-flint": str(flint.__version__), "numpy": np.__version__, "scipy": scipy.__version__,
            "python": platform.python_version()}


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` proved, over what, and with what (see the module docstring)."""

    scenario: str
    controller: str
    settings: dict[str, Any]
    gains: dict[str, Any]
    region: Region
    premises: tuple[P.Premise, ...]
    ratio_bound: dict[str, Any]
    inertia: dict[str, Any]
    versions: dict[str, str] = field(default_factory=versions)
    wall_s: float = 0.0

    @property
    def open_premises(self) -> list[P.Premise]:
        """The required premises not proved to hold."""
        return [p for p in self.premises if p.required and not p.holds]

    @property
    def certified(self) -> bool:
        return not self.open_premises

    @property
    def verdict(self) -> str:
        return "certified" if self.certified else "not certified"

    def premise(self, name: str) -> P.Premise:
        for p in self.premises:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "verdict": self.verdict,
            "open_premises": [f"{p.name}: {p.status}" for p in self.open_premises],
            "scenario": self.scenario, "controller": self.controller, "gains": self.gains, "settings": self.settings,
            "region": self.region.to_dict(), "premises": [p.to_dict() for p in self.premises],
            "ratio_bound": self.ratio_bound, "inertia": self.inertia, "versions": self.versions, "wall_s": self.wall_s,
            "what_is_proven": ("each premise with status 'certified' holds at every state of the region (ball arithmetic or "
                               "exact rationals); 'sampled, not certified' held at sampled points only; the region is not "
                               "proved invariant: a run must stay inside it (adaptarm verify --certificate)"),
        }

    def write(self, folder: str | Path) -> Path:
        """Write ``folder/certificate.json`` atomically; returns its path."""
        path = Path(folder) / "certificate.json"
        atomic_write_text(path, dumps_strict(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def from_dict(cls, data: Any, name: str = "certificate") -> Certificate:
        """Rebuild a certificate; anything missing or malformed is a ParameterError naming ``name``."""
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise ParameterError(name, f"not an adaptarm certificate (expected format {FORMAT!r})")
        try:
            premises = tuple(P.Premise.from_dict(p) for p in data["premises"])
            return cls(scenario=str(data["scenario"]), controller=str(data["controller"]), settings=dict(data["settings"]),
                       gains=dict(data["gains"]), region=region_from_dict(data["region"], f"{name}.region"), premises=premises,
                       ratio_bound=dict(data["ratio_bound"]), inertia=dict(data["inertia"]), versions=dict(data["versions"]),
                       wall_s=float(data["wall_s"]))
        except ParameterError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(name, f"malformed certificate ({type(exc).__name__}: {str(exc)[:120]})") from None


def region_from_dict(data: Any, name: str = "region") -> Region:
    """The :class:`Region` of :meth:`Region.to_dict` (validated again)."""
    if not isinstance(data, Mapping):
        raise ParameterError(name, "expected a table")
    bounds = data.get("estimator_bounds")
    estimator = None if bounds is None else (tuple(bounds["delta_min"]), tuple(bounds["delta_max"]))
    parts = {k: tuple(tuple(iv) for iv in data[k]) for k in KEYS if data.get(k) is not None}
    return Region(**parts, estimator_bounds=estimator, source=str(data.get("source", "given")))


def load_certificate(path: str | Path, name: str = "--certificate") -> Certificate:
    """Read ``certificate.json`` (or a folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "certificate.json"
    try:
        blob = read_regular_bytes(p, MAX_CERTIFICATE_BYTES)
        data = loads_json_text(blob)
    except (OSError, ValueError) as exc:
        raise ParameterError(name, f"cannot read {p}: {str(exc)[:160]}") from None
    return Certificate.from_dict(data, name)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ParameterError(name, f"must be a finite number > 0, got {value!r}")
    return float(value)


def certify(
    scenario: Any, controller: str, *, settings: Any = None, region: Region | Mapping[str, Any] | None = None,
    horizon: float | None = None, rel_tol: float = 0.05, max_boxes: int = 20000, seed: int = 0, **bound_options: Any,
) -> Certificate:
    """Decide every premise for ``scenario`` under ``controller`` over ``region``.

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (or its name).
    controller : str
        An adaptive law: ``sac``, ``bac`` or ``pac``.
    settings : settings model, dict or None
        The scenario's settings, or ``--set`` style overrides of its defaults (gains, plant, rate).
    region : Region, dict or None
        The region, or overrides of the scenario's default (:func:`~adaptarm.certify.region.region_from_scenario`).
    horizon : float, optional
        Time span [s] of the default trajectory box (default ``t_final``).
    rel_tol, max_boxes, seed, **bound_options
        Passed to :func:`~adaptarm.certify.bound.ratio_bound`.
    """
    from ..laws.controllers import AdaptiveController
    from ..scenarios.registry import get_scenario

    started = time.perf_counter()
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    if settings is None or isinstance(settings, Mapping):
        settings = scenario.settings(dict(settings or {}))
    scenario.check_controller(controller)
    setup = scenario.build(settings, controller)
    ctrl = setup.controller
    if not isinstance(ctrl, AdaptiveController):
        raise ParameterError("--controller", f"{controller!r} has no stability argument to certify; use sac, bac or pac")
    if not isinstance(region, Region):
        region = region_from_scenario(scenario, controller, settings=settings, overrides=region, horizon=horizon)
    if region.n_joints != setup.model.n_joints:
        raise ParameterError("region", f"has {region.n_joints} joints, the arm {setup.model.n_joints}")
    rb = ratio_bound(setup.model, ctrl.mu, region, rel_tol=rel_tol, max_boxes=max_boxes, seed=seed, **bound_options)
    inertia = P.inertia_bound(setup.model, region, seed=seed)
    return certificate_from_bounds(scenario, controller, settings, setup, region, rb, inertia,
                                   wall_s=time.perf_counter() - started)


def certificate_from_bounds(
    scenario: Any, controller: str, settings: Any, setup: Any, region: Region, rb: RatioBound, inertia: P.InertiaBound,
    *, wall_s: float = 0.0,
) -> Certificate:
    """The premises decided for the closed loop ``setup`` (built from ``settings``) with bounds already
    computed over ``region``: ``rb`` for the controller's ``mu`` and ``inertia`` for the plant.

    :func:`certify` computes both bounds and calls this; the gain search (:mod:`adaptarm.certify.search`)
    computes them once per ``mu`` and calls this for every candidate (X and M do not depend on rho, kn,
    Kr or the adaptation gains).  The caller vouches that ``rb`` was computed for ``setup.controller.mu``
    over ``region``; :func:`certify` is the path that cannot get this wrong."""
    if rb.region != region:  # the bound must be over the very region the certificate states
        raise ValueError("the ratio bound was computed over another region than the certificate's")
    ctrl = setup.controller
    options = setup.options
    rate = _positive("rate_hz", float(getattr(options, "rate_hz", 0.0) or 0.0)) if options.mode == "sampled" else 0.0
    premises = (
        P.ratio_premise(rb, ctrl.rho0, ctrl.rho1),
        P.gain_condition(ctrl.kr, ctrl.mu, ctrl.kn),
        P.effectiveness_premise(ctrl, region),
        P.lyapunov_premise(ctrl, inertia),
        P.discrete_margin_premise(ctrl, region, inertia, mode=options.mode, rate_hz=rate),
        P.decrease_condition(ctrl.kr, ctrl.mu, ctrl.kn, ctrl.rho0, rb),
    )
    ratio = rb.to_dict()
    ratio.pop("region", None)  # stated once, at the top
    return Certificate(
        scenario=scenario.name, controller=controller, settings=settings.model_dump(mode="json"),
        gains=json.loads(dumps_strict(ctrl.settings())), region=region, premises=premises, ratio_bound=ratio,
        inertia=asdict(inertia), wall_s=wall_s,
    )


def closed_loop_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings that define the closed loop (all but :data:`RUN_ONLY_SETTINGS`)."""
    return {k: v for k, v in settings.items() if k not in RUN_ONLY_SETTINGS}
