"""The region a certificate covers: the states on which the stability argument's premises must hold.

A :class:`Region` is a box in the variables that the auxiliary term X of (3.28) and the update laws
depend on:

- ``qd``, ``dqd``, ``ddqd``: the desired trajectory's range, one ``(low, high)`` interval per joint
  (by default the range of the scenario's trajectory sampled over its horizon, padded; see
  :func:`region_from_scenario`);
- ``e``, ``r``: the tracking error ``e = qd - q`` and the filtered error ``r = de + mu e``, intervals
  that contain 0 and have a positive width, so that ``z = [e; r]`` ranges over a box around the
  trajectory (the bound of ``||X|| / ||z||`` is over ``z != 0`` in that box);
- ``delta_hat``: the effectiveness estimates (inside the estimator's bounds ``[delta_min,
  delta_max]``), and ``delta``: the true effectiveness (inside the same bounds, as the proofs assume).
  Laws that estimate no effectiveness (SAC) have neither bound on ``delta_hat``.

X itself depends on the trajectory and the errors only (not on the estimates), so the bound of
:mod:`adaptarm.certify.bound` holds for every estimate; the estimates' and the effectiveness's
intervals are stated for the other premises of the certificate.

What the region does *not* prove: that a run stays inside it.  The default trajectory box is a sampled
range with a margin, and a run that starts off the trajectory (thesis-ch4 starts 0.5 rad away) is
outside a small error box until its error has shrunk.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError

Interval = tuple[float, float]
Intervals = tuple[Interval, ...]

TRAJECTORY_KEYS = ("qd", "dqd", "ddqd")
ERROR_KEYS = ("e", "r")
ESTIMATE_KEYS = ("delta_hat", "delta")
KEYS = TRAJECTORY_KEYS + ERROR_KEYS + ESTIMATE_KEYS
UNITS = {"qd": "rad", "dqd": "rad/s", "ddqd": "rad/s^2", "e": "rad", "r": "rad/s", "delta_hat": "", "delta": ""}


def _number(name: str, value: Any) -> float:
    """``value`` as a finite float; booleans, strings and NaN are refused naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(name, f"expected a number, got {value!r}"[:160])
    x = float(value)
    if not math.isfinite(x):
        raise ParameterError(name, f"must be a finite number, got {x}")
    return x


def _pair(name: str, value: Any) -> Interval:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ParameterError(name, f"expected an interval [low, high], got {value!r}"[:160])
    return _number(name, value[0]), _number(name, value[1])


def parse_intervals(name: str, value: Any, n_joints: int, *, symmetric: bool) -> Intervals:
    """One interval per joint from what a user writes.

    ``[[low, high], ...]`` (one pair per joint) always; where ``symmetric`` (the error boxes) also a
    half-width ``h`` (``[-h, h]`` for every joint) or one half-width per joint ``[h1, h2, ...]``.
    Checks only the form; :class:`Region` checks the ranges.
    """
    if symmetric and not isinstance(value, (list, tuple)):
        h = _number(name, value)
        if h <= 0.0:
            raise ParameterError(name, f"a half-width must be > 0, got {h}")
        return tuple((-h, h) for _ in range(n_joints))
    if not isinstance(value, (list, tuple)):
        raise ParameterError(name, f"expected {n_joints} intervals [[low, high], ...], got {value!r}"[:160])
    if len(value) != n_joints:
        raise ParameterError(name, f"expected {n_joints} entries (one per joint), got {len(value)}")
    if symmetric and all(not isinstance(v, (list, tuple)) for v in value):
        out = []
        for i, v in enumerate(value):
            h = _number(f"{name}[{i}]", v)
            if h <= 0.0:
                raise ParameterError(f"{name}[{i}]", f"a half-width must be > 0, got {h}")
            out.append((-h, h))
        return tuple(out)
    return tuple(_pair(f"{name}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True)
class Region:
    """A validated box of states (see the module docstring); every interval is ``(low, high)``.

    Construction checks every rule and raises :class:`~adaptarm.errors.ParameterError` naming the key
    (``region.e[1]``) and the allowed range: one interval per joint, finite, ``low <= high``; ``e`` and
    ``r`` contain 0 with ``low < high``; ``delta_hat`` and ``delta`` inside ``estimator_bounds`` (and
    ``delta > -1``); no ``delta_hat`` interval for a law that estimates none.

    Parameters
    ----------
    qd, dqd, ddqd : intervals
        Desired position [rad], velocity [rad/s] and acceleration [rad/s^2] per joint.
    e, r : intervals
        Tracking error [rad] and filtered error [rad/s] per joint.
    delta_hat, delta : intervals or None
        Effectiveness estimates and true effectiveness per joint.
    estimator_bounds : (delta_min, delta_max) or None
        The estimator's bounds the two previous entries were checked against (None: no estimator).
    source : str
        How the region was made (stated in the certificate).
    """

    qd: Intervals
    dqd: Intervals
    ddqd: Intervals
    e: Intervals
    r: Intervals
    delta_hat: Intervals | None = None
    delta: Intervals | None = None
    estimator_bounds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    source: str = field(default="given", compare=False)

    def __post_init__(self) -> None:
        n = len(self.qd)
        if n == 0:
            raise ParameterError("region.qd", "expected one interval per joint, got none (an empty region)")
        for key in KEYS:
            value = getattr(self, key)
            if value is None:
                continue
            if len(value) != n:
                raise ParameterError(f"region.{key}", f"expected {n} intervals (one per joint, as qd), got {len(value)}")
            clean = tuple(_pair(f"region.{key}[{i}]", v) for i, v in enumerate(value))
            object.__setattr__(self, key, clean)  # tuples of floats whatever sequences came in
            for i, (lo, hi) in enumerate(clean):
                where = f"region.{key}[{i}]"
                if lo > hi:
                    raise ParameterError(where, f"inverted interval [{lo:g}, {hi:g}]: need low <= high")
                if key in ERROR_KEYS and not (lo <= 0.0 <= hi and lo < hi):
                    raise ParameterError(where, f"must contain 0 and have a positive width (low <= 0 <= high, low < high), "
                                                f"got [{lo:g}, {hi:g}]: the bound is over errors around the trajectory")
        self._check_estimates(n)

    def _check_estimates(self, n: int) -> None:
        bounds = self.estimator_bounds
        if bounds is not None:
            lower, upper = (tuple(_number("region.estimator_bounds", x) for x in side) for side in bounds)
            if len(lower) != n or len(upper) != n:
                raise ParameterError("region.estimator_bounds", f"expected {n} lower and {n} upper bounds")
            object.__setattr__(self, "estimator_bounds", (lower, upper))
        elif self.delta_hat is not None:
            raise ParameterError("region.delta_hat", "this law estimates no effectiveness: leave delta_hat out")
        for key in ESTIMATE_KEYS:
            value = getattr(self, key)
            if value is None:
                continue
            for i, (lo, hi) in enumerate(value):
                where = f"region.{key}[{i}]"
                if key == "delta" and lo <= -1.0:
                    raise ParameterError(where, f"must be > -1 (Lambda = I + delta positive definite), got [{lo:g}, {hi:g}]")
                if bounds is not None:
                    blo, bhi = bounds[0][i], bounds[1][i]
                    if lo < blo or hi > bhi:
                        raise ParameterError(where, f"[{lo:g}, {hi:g}] is outside the estimator's bounds: must lie in "
                                                    f"[delta_min, delta_max] = [{blo:g}, {bhi:g}]")

    @property
    def n_joints(self) -> int:
        return len(self.qd)

    def box(self) -> tuple[Intervals, ...]:
        """The five state boxes in order ``(qd, dqd, ddqd, e, r)``."""
        return self.qd, self.dqd, self.ddqd, self.e, self.r

    def to_dict(self) -> dict[str, Any]:
        """Plain lists (JSON, TOML), with the units and how the region was made."""
        out: dict[str, Any] = {k: [list(iv) for iv in getattr(self, k)] for k in KEYS if getattr(self, k) is not None}
        if self.estimator_bounds is not None:
            out["estimator_bounds"] = {"delta_min": list(self.estimator_bounds[0]), "delta_max": list(self.estimator_bounds[1])}
        out["units"] = {k: UNITS[k] for k in KEYS if getattr(self, k) is not None}
        out["source"] = self.source
        return out

    def with_overrides(self, overrides: Mapping[str, Any] | None, name: str = "region") -> Region:
        """This region with the entries of ``overrides`` (a dict or a TOML table) replaced.

        Keys: ``qd``, ``dqd``, ``ddqd`` (pairs per joint), ``e``, ``r`` (pairs, or half-widths: one
        number or one per joint), ``delta_hat``, ``delta`` (pairs).  An unknown key lists the valid ones.
        """
        changes = _parse_overrides(overrides, self.n_joints, name)
        if not changes:
            return self
        return replace(self, **changes, source=f"{self.source}; overridden: {', '.join(sorted(changes))}")


def _parse_overrides(overrides: Mapping[str, Any] | None, n_joints: int, name: str) -> dict[str, Intervals]:
    """The region entries of ``overrides`` parsed (:func:`parse_intervals`); an unknown key lists the valid ones."""
    if not overrides:
        return {}
    if not isinstance(overrides, Mapping):
        raise ParameterError(name, f"expected a table of region entries, got {type(overrides).__name__}")
    changes: dict[str, Intervals] = {}
    for key, value in overrides.items():
        if key not in KEYS:
            raise ParameterError(f"{name}.{str(key)[:60]}", f"unknown key; valid keys: {', '.join(KEYS)}")
        changes[key] = parse_intervals(f"{name}.{key}", value, n_joints, symmetric=key in ERROR_KEYS)
    return changes


def region_from_mapping(
    data: Mapping[str, Any], n_joints: int, *,
    estimator_bounds: tuple[Sequence[float], Sequence[float]] | None = None, name: str = "region",
) -> Region:
    """A region given whole by a dict or TOML table (every trajectory and error key required)."""
    missing = [k for k in TRAJECTORY_KEYS + ERROR_KEYS if k not in data]
    if missing:
        raise ParameterError(f"{name}.{missing[0]}", f"missing; a region needs {', '.join(TRAJECTORY_KEYS + ERROR_KEYS)}")
    unknown = [k for k in data if k not in KEYS]
    if unknown:
        raise ParameterError(f"{name}.{str(unknown[0])[:60]}", f"unknown key; valid keys: {', '.join(KEYS)}")
    parsed = {k: parse_intervals(f"{name}.{k}", v, n_joints, symmetric=k in ERROR_KEYS) for k, v in data.items()}
    bounds = None if estimator_bounds is None else (tuple(estimator_bounds[0]), tuple(estimator_bounds[1]))
    return Region(**parsed, estimator_bounds=bounds, source="given")


def region_table_from_toml(path: str | Path, name: str = "REGION") -> dict[str, Any]:
    """The ``[region]`` table of a TOML file (or the whole file if it has none), for
    :meth:`Region.with_overrides` or :func:`region_from_mapping`."""
    from .._toml import load_toml

    table = load_toml(path, name)
    inner = table.get("region", table)
    if not isinstance(inner, dict):
        raise ParameterError(f"{name}.region", "expected a table")
    return inner


def region_from_scenario(
    scenario: Any, controller: str, *, settings: Any = None, overrides: Mapping[str, Any] | None = None,
    horizon: float | None = None, padding: float = 0.05, samples: int = 20001,
    e: float | Sequence[float] = 0.05, r: float | Sequence[float] = 0.2,
) -> Region:
    """The default region of a scenario and controller, with ``overrides`` applied.

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (or its name).
    controller : str
        The law (``bac``, ``pac``, ``sac``): its estimator's bounds bound ``delta_hat`` and ``delta``.
    settings : settings model, dict or None
        The scenario's settings, or ``--set`` style overrides of its defaults.
    overrides : dict or None
        Region entries replacing the defaults (see :meth:`Region.with_overrides`).
    horizon : float, optional
        Time span [s] over which the trajectory is sampled (> 0; default the scenario's ``t_final``).
    padding : float
        Each trajectory interval is widened on both sides by ``padding`` times its width, and by at
        least ``1e-9`` (``0 <= padding <= 1``): a margin for what the sampling misses.
    samples : int
        Instants on ``[0, horizon]`` (>= 2).
    e, r : float or per-joint floats
        Half-widths of the error boxes (> 0): ``|e_i| <= e``, ``|r_i| <= r``.
    """
    from ..laws.controllers import _EffectivenessEstimating
    from ..scenarios.registry import get_scenario

    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    if settings is None or isinstance(settings, Mapping):
        settings = scenario.settings(dict(settings or {}))
    padding = _number("padding", padding)
    if not 0.0 <= padding <= 1.0:
        raise ParameterError("padding", f"must be in [0, 1], got {padding}")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ParameterError("samples", f"must be an integer >= 2, got {samples!r}")
    setup = scenario.build(settings, controller)
    t_final = float(setup.options.t_final if horizon is None else _number("horizon", horizon))
    if not t_final > 0.0:
        raise ParameterError("horizon", f"must be > 0 s, got {t_final}")
    t = np.linspace(0.0, t_final, int(samples))
    refs = setup.trajectory.evaluate_many(t)
    n = setup.model.n_joints
    boxes = {}
    for key, values in zip(TRAJECTORY_KEYS, refs, strict=True):
        lo, hi = np.min(values, axis=0), np.max(values, axis=0)
        pad = np.maximum(padding * (hi - lo), 1e-9)
        boxes[key] = tuple((float(a), float(b)) for a, b in zip(lo - pad, hi + pad, strict=True))
    boxes["e"] = parse_intervals("e", e, n, symmetric=True)
    boxes["r"] = parse_intervals("r", r, n, symmetric=True)
    ctrl = setup.controller
    bounds = None
    if isinstance(ctrl, _EffectivenessEstimating):
        bounds = (tuple(float(x) for x in ctrl.lower), tuple(float(x) for x in ctrl.upper))
        boxes["delta_hat"] = tuple(zip(bounds[0], bounds[1], strict=True))
    lam = getattr(setup.effectiveness, "effectiveness", setup.effectiveness)  # an Actuation's Lambda
    deltas = np.array([lam.delta(float(tk)) for tk in t[:: max(1, len(t) // 2000)]] + [lam.delta(t_final)])
    boxes["delta"] = tuple((float(a), float(b)) for a, b in zip(deltas.min(axis=0), deltas.max(axis=0), strict=True))
    source = (f"{scenario.name} / {controller}: trajectory sampled at {samples} instants on [0, {t_final:g}] s, padded by "
              f"{padding:g} of each range; |e| <= {e}, |r| <= {r}")
    given = _parse_overrides(overrides, n, "region")
    if given:
        source += f"; overridden: {', '.join(sorted(given))}"
    try:
        return Region(**{**boxes, **given}, estimator_bounds=bounds, source=source)
    except ParameterError as exc:
        if exc.parameter.startswith("region.delta[") and "delta" not in given:
            raise ParameterError(exc.parameter, exc.message + " (the scenario's true delta; the proof assumes it inside: "
                                                              "give region.delta to state another range)") from None
        raise
