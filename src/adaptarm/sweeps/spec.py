"""Sweep specifications (TOML, validated with pydantic) and their expansion into runs.

A sweep is a base scenario with settings, the controllers to compare, and dimensions to vary:

* ``[[grid]]``: a grid over one setting (``values = [...]`` or ``linspace = [start, stop, count]``);
  several grids form their cartesian product;
* ``[[random]]``: a random draw of one setting per run (``dist = "uniform"`` or ``"loguniform"`` with
  ``low``/``high``, ``"normal"`` with ``mean``/``std``), ``draws`` of them at each grid point;
* ``[[points]]``: explicit points, each a table of settings that change together (a chapter 5 case:
  its ``delta``, bounds and gains), every point with the same keys; their product with the grids
  (points outer, grids inner);
* ``[model_error]``: a relative error on every uncertain physical parameter of the plant
  (``relative = 0.1``: uniform in +-10 %, or ``dist = "normal"`` with that standard deviation), so
  that the plant differs from the model the controller knows.

A key names a setting of the scenario (``rate_hz``) or one joint's entry of a per-joint setting
(``delta[0]``).  Every random value of a run comes from its own seed,
``SeedSequence(seed, spawn_key=(grid point, draw))``: the table is identical however the sweep is
split into chunks or spread over workers, and the controllers of one grid point and draw see the same
draws (common random numbers).

Example (``examples/ch4-deficiency-map.toml``)::

    scenario = "thesis-ch4"
    controllers = ["sac", "bac", "pac"]
    [settings]
    t_final = 20.0
    [[grid]]
    key = "delta[0]"
    linspace = [-0.9, 0.5, 15]
    [[grid]]
    key = "delta[1]"
    linspace = [-0.9, 0.5, 15]
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, NonNegativeFloat, model_validator

from ..errors import ParameterError
from ..scenarios import get_scenario
from ..scenarios.base import Scenario, parse_model, read_toml

_KEY = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(\[(?P<index>0|[1-9][0-9]*)\])?$")
MAX_RUNS = 5_000_000
CHECKED_RUNS = 100_000  # runs Expansion.check_all validates before any work (the rest are checked as they run)


class Grid(BaseModel):
    """One grid dimension."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    key: str
    values: list[Any] | None = None
    linspace: tuple[float, float, int] | None = Field(None, strict=False)  # TOML gives a list

    @model_validator(mode="after")
    def _one_kind(self) -> Grid:
        if (self.values is None) == (self.linspace is None):
            raise ValueError("give exactly one of 'values' or 'linspace'")
        if self.values is not None and not self.values:
            raise ValueError("'values' is empty")
        if self.linspace is not None:
            start, stop, count = self.linspace
            if not 1 <= count <= MAX_RUNS:
                raise ValueError(f"linspace count must be in [1, {MAX_RUNS}], got {count}")
            if not (np.isfinite(start) and np.isfinite(stop)):
                raise ValueError("linspace start and stop must be finite")
        return self

    def points(self) -> list[Any]:
        if self.values is not None:
            return list(self.values)
        start, stop, count = self.linspace  # type: ignore[misc]
        return [float(v) for v in np.linspace(start, stop, count)]


class RandomDimension(BaseModel):
    """One setting drawn at random for every run."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    key: str
    dist: Literal["uniform", "normal", "loguniform"]
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = Field(None, ge=0)

    @model_validator(mode="after")
    def _parameters(self) -> RandomDimension:
        if self.dist in ("uniform", "loguniform"):
            if self.low is None or self.high is None or self.mean is not None or self.std is not None:
                raise ValueError(f"dist {self.dist!r} takes 'low' and 'high' (and no 'mean'/'std')")
            if not (np.isfinite(self.low) and np.isfinite(self.high)) or not self.low < self.high:
                raise ValueError(f"need finite low < high, got low={self.low}, high={self.high}")
            if self.dist == "loguniform" and self.low <= 0:
                raise ValueError(f"loguniform needs low > 0, got {self.low}")
        else:
            if self.mean is None or self.std is None or self.low is not None or self.high is not None:
                raise ValueError("dist 'normal' takes 'mean' and 'std' (and no 'low'/'high')")
            if not np.isfinite(self.mean) or not np.isfinite(self.std):
                raise ValueError("mean and std must be finite")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        if self.dist == "uniform":
            return float(rng.uniform(self.low, self.high))
        if self.dist == "loguniform":
            return float(np.exp(rng.uniform(np.log(self.low), np.log(self.high))))  # type: ignore[arg-type]
        return float(rng.normal(self.mean, self.std))


class ModelError(BaseModel):
    """A relative error on every uncertain physical parameter of the plant (setting ``plant_error``)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    relative: float = Field(gt=0, lt=1)
    dist: Literal["uniform", "normal"] = "uniform"  # normal: clipped at -0.95 so that no parameter changes sign
    parameters: list[str] | None = Field(None, min_length=1)  # default: every one the scenario names uncertain

    @model_validator(mode="after")
    def _distinct(self) -> ModelError:
        if self.parameters is not None and len(set(self.parameters)) != len(self.parameters):
            raise ValueError("parameters are listed twice")
        return self

    def draw(self, rng: np.random.Generator, names: tuple[str, ...]) -> dict[str, float]:
        if self.dist == "uniform":
            values = rng.uniform(-self.relative, self.relative, len(names))
        else:  # clipped so that no parameter changes sign
            values = np.clip(rng.normal(0.0, self.relative, len(names)), -0.95, None)
        return {name: float(v) for name, v in zip(names, values, strict=True)}


class SweepSpec(BaseModel):
    """A whole sweep (the TOML file)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    scenario: str
    controllers: list[str] = Field(min_length=1)
    settings: dict[str, Any] = {}
    grid: list[Grid] = []
    points: list[dict[str, Any]] = []
    random: list[RandomDimension] = []
    draws: int = Field(1, ge=1)
    model_error: ModelError | None = None
    seed: int = Field(0, ge=0)
    chunk_size: int = Field(20, ge=1, le=100_000)
    traces: bool = False
    trace_decimation: int = Field(10, ge=1)
    metric: str = "ise"  # what sweep-report maps by default
    # e.g. {max_error_deg = 2.0}: runs that meet every bound on every joint (the report's share and boundary);
    # each name a metric of the table (checked when the sweep starts), each bound >= 0 (metrics never are below)
    requirement: dict[str, NonNegativeFloat] = {}

    @model_validator(mode="after")
    def _draws(self) -> SweepSpec:
        if self.draws > 1 and not self.random and self.model_error is None:
            raise ValueError("draws > 1 needs a [[random]] dimension or [model_error] (the draws would be identical)")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError("controllers are listed twice")
        if self.points:
            keys = set(self.points[0])
            if not keys:
                raise ValueError("points[0] is empty: a point sets at least one setting")
            odd = next((i for i, p in enumerate(self.points) if set(p) != keys), None)
            if odd is not None:
                raise ValueError(f"points[{odd}] sets {sorted(set(self.points[odd]))}, points[0] sets {sorted(keys)}: "
                                 "every point sets the same keys")
        return self


@dataclass(frozen=True)
class PlannedRun:
    """One row of the sweep: its index, where it sits, and the settings it overrides."""

    index: int
    point: int
    draw: int
    controller: str
    varied: dict[str, Any]  # the varied keys as written in the spec (``delta[0]``) -> value
    overrides: dict[str, Any]  # the full ``--set`` overrides of the run (base settings included)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep specification; errors name the key.  A relative ``urdf:PATH``
    scenario is the file's path from the specification's folder."""
    data = read_toml(path, "SPEC")
    scenario = data.get("scenario")
    if isinstance(scenario, str) and scenario.startswith("urdf:") and scenario[5:].strip():
        file = Path(scenario[5:]).expanduser()
        if not file.is_absolute():
            data["scenario"] = f"urdf:{(Path(path).resolve().parent / file).resolve()}"
    return parse_spec(data)


def parse_spec(data: dict[str, Any]) -> SweepSpec:
    return parse_model(SweepSpec, data, "SPEC", {"grid": Grid, "random": RandomDimension, "model_error": ModelError})


def _setting_values(spec: SweepSpec, name: str) -> list[dict[str, Any]]:
    """Every value setting ``name`` takes in the sweep, each as ``{name: value}`` (none: its default)."""
    values: list[Any] = []
    if name in spec.settings:
        values.append(spec.settings[name])
    for g in spec.grid:
        if g.key == name:
            values += g.points()
    values += [p[name] for p in spec.points if name in p]
    return [{name: v} for v in values] or [{}]


def spec_inputs(spec: SweepSpec) -> dict[str, dict[str, str]]:
    """The input files whose content decides the table (``{role: {"file", "sha256", "path"}}``): the
    URDF of a ``urdf:`` or URDF scenario, the QArm's fitted hardware effects where the sweep uses the
    ``hardware`` fidelity (:func:`adaptarm.reports.store.input_files`)."""
    from ..reports.store import input_digests, input_files

    scenario = get_scenario(spec.scenario)
    files = input_files(scenario, _setting_values(spec, "fidelity"))
    digests = input_digests(files)
    return {role: {**d, "path": str(files[role])} for role, d in digests.items()}


def spec_hash(spec: SweepSpec, inputs: dict[str, dict[str, str]] | None = None) -> str:
    """Hash of everything that decides the table: the spec (the chunk size included, since chunk files
    are numbered by it) and the content of its input files (:func:`spec_inputs`), not their paths, so
    that a moved checkout resumes and an edited URDF does not."""
    dump = spec.model_dump(mode="json")
    inputs = spec_inputs(spec) if inputs is None else inputs
    if inputs:
        if dump["scenario"].startswith("urdf:"):
            dump["scenario"] = "urdf:"  # where the file is is not what it holds
        dump["input_sha256"] = {role: d["sha256"] for role, d in sorted(inputs.items())}
    blob = json.dumps(dump, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _split_key(where: str, key: str) -> tuple[str, int | None]:
    match = _KEY.match(key)
    if not match:
        raise ParameterError(where, f"must be a setting name or name[joint], got {key!r}")
    index = match.group("index")
    return match.group("name"), None if index is None else int(index)


class Expansion:
    """The runs of a spec, computed on demand (a sweep of millions of runs is never held in memory)."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self.scenario: Scenario = get_scenario(spec.scenario)
        for c in spec.controllers:
            try:
                self.scenario.check_controller(c)
            except ParameterError as exc:
                raise ParameterError("controllers", exc.message) from None
        # the base settings are validated with each varied setting at a representative value (its first
        # grid point, its distribution's low end or mean): a rule across settings (a step fault needs
        # both delta_after and t_fault) may hold only with the varied ones
        sample = {}
        for dim in (*spec.grid, *spec.random):
            name, index = _split_key("grid", dim.key) if _KEY.match(dim.key) else (dim.key, None)
            if index is None:
                sample[name] = dim.points()[0] if isinstance(dim, Grid) else (dim.low if dim.low is not None else dim.mean)
        if spec.points:
            sample.update(spec.points[0])
        try:
            self.base = self.scenario.settings({**spec.settings, **sample})  # names the key
        except ParameterError as exc:
            if exc.parameter in sample:  # a varied setting's own values are checked per dimension below
                self.base = self.scenario.settings(spec.settings)
            else:
                raise
        valid = [k for k in self.scenario.settings_model.model_fields if k not in self.scenario.fixed_settings()]
        self.keys: list[tuple[str, str, int | None]] = []
        for kind, dims in (("grid", spec.grid), ("random", spec.random)):
            for i, dim in enumerate(dims):
                where = f"{kind}[{i}].key"
                name, index = _split_key(where, dim.key)
                if name not in valid:
                    raise ParameterError(where, f"unknown setting {name!r} for scenario {self.scenario.name!r}; "
                                                f"valid keys: {', '.join(valid)}")
                if name == "plant_error":
                    raise ParameterError(where, "use [model_error] to vary plant parameters")
                if index is None and name in spec.settings:
                    raise ParameterError(where, f"{name!r} is also set in [settings]; a varied setting takes its values "
                                                "from the dimension only")
                self.keys.append((dim.key, name, index))
        seen = [k for k, _, _ in self.keys]
        if len(set(seen)) != len(seen):
            raise ParameterError("grid", f"a key is varied twice: {min(k for k in seen if seen.count(k) > 1)}")
        names = {n for _, n, i in self.keys if i is None}
        clash = [k for k, n, i in self.keys if i is not None and n in names]
        if clash:
            raise ParameterError(clash[0], "varies one entry of a setting that is also varied as a whole")
        # the arm's joints, from the scenario's own defaults (the base alone may be incomplete, e.g. a step
        # fault whose size the sweep varies)
        self.n_joints = self.scenario.build(self.scenario.settings(), self.scenario.controllers[0]).model.n_joints
        for (key, name, index), dim in zip(self.keys, [*spec.grid, *spec.random], strict=True):
            if index is None:
                continue
            if index >= self.n_joints:
                raise ParameterError(key, f"joint index must be < {self.n_joints}, got {index}")
            current = spec.settings.get(name, getattr(self.base, name))
            if current is None:
                raise ParameterError(key, f"{name!r} has no per-joint default; set {name} = [...] in [settings]")
            entries = current if isinstance(current, list) else [current]
            numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in entries)
            if not numeric or len(entries) not in (1, self.n_joints):
                raise ParameterError(key, f"{name!r} is not a per-joint setting of {self.n_joints} numbers "
                                          f"(its value: {current!r})")
            if isinstance(dim, Grid):
                bad = [v for v in dim.points() if isinstance(v, bool) or not isinstance(v, (int, float))]
                if bad:
                    raise ParameterError(key, f"one joint's entry takes numbers, got {bad[0]!r}")
        self.uncertain: tuple[str, ...] = ()
        if spec.model_error is not None:
            allowed = self.scenario.uncertain_parameters()
            chosen = tuple(spec.model_error.parameters or allowed)
            if not allowed:
                raise ParameterError("model_error", f"scenario {self.scenario.name!r} has no uncertain plant parameters")
            bad = [p for p in chosen if p not in allowed]
            if bad:
                raise ParameterError("model_error.parameters", f"unknown parameter {bad[0]!r}; valid: {', '.join(allowed)}")
            both = sorted(set(chosen) & set(spec.settings.get("plant_error") or {}))
            if both:
                raise ParameterError("settings.plant_error", f"{both[0]!r} is also drawn by [model_error]; set it in one "
                                                             "place only")
            self.uncertain = chosen
        self.point_keys: list[str] = sorted(spec.points[0]) if spec.points else []
        taken = {n for _, n, _ in self.keys}
        for key in self.point_keys:
            if key not in valid:
                raise ParameterError(f"points.{key}", f"unknown setting for scenario {self.scenario.name!r}; valid keys: "
                                                      f"{', '.join(valid)}")
            if key in spec.settings or key in taken:
                raise ParameterError(f"points.{key}", "is also set in [settings] or varied by a grid: set it in one place")
            if key == "plant_error" and spec.model_error is not None:
                raise ParameterError("points.plant_error", "is also drawn by [model_error]: set it in one place")
        self.grid_points = [g.points() for g in spec.grid]
        self.n_grid = math.prod(len(p) for p in self.grid_points)  # exact integers, no overflow
        self.n_points = self.n_grid * max(1, len(spec.points))
        self.n_runs = self.n_points * spec.draws * len(spec.controllers)
        if self.n_runs > MAX_RUNS:
            raise ParameterError("grid", f"{self.n_runs} runs is more than the {MAX_RUNS} a sweep accepts")

    def varied_columns(self) -> list[str]:
        cols = [key for key, _, _ in self.keys[: len(self.spec.grid)]] + list(self.point_keys)
        cols += [key for key, _, _ in self.keys[len(self.spec.grid):]]
        cols += [f"plant_error.{p}" for p in self.uncertain]
        return cols

    def run(self, index: int) -> PlannedRun:
        """The ``index``-th run (order: grid point, then draw, then controller)."""
        spec = self.spec
        per_point = spec.draws * len(spec.controllers)
        point, rest = divmod(index, per_point)
        draw, c = divmod(rest, len(spec.controllers))
        varied: dict[str, Any] = {}
        which, in_grid = divmod(point, self.n_grid)  # points outer, grids inner
        if self.grid_points:
            coords = np.unravel_index(in_grid, [len(p) for p in self.grid_points])
            for (key, _, _), values, at in zip(self.keys[: len(spec.grid)], self.grid_points, coords, strict=True):
                varied[key] = values[int(at)]
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(point, draw)))
        for (key, _, _), dim in zip(self.keys[len(spec.grid):], spec.random, strict=True):
            varied[key] = dim.draw(rng)
        plant_error = spec.model_error.draw(rng, self.uncertain) if spec.model_error is not None else None
        overrides = dict(spec.settings)
        if spec.points:
            for key in self.point_keys:
                varied[key] = spec.points[which][key]
                overrides[key] = spec.points[which][key]
        for key, name, idx in self.keys:
            if idx is None:
                overrides[name] = self._typed(name, varied[key])
            else:
                current = overrides.get(name, getattr(self.base, name))
                vec = [float(v) for v in np.broadcast_to(np.asarray(current, dtype=float), (self.n_joints,))]
                vec[idx] = float(varied[key])
                overrides[name] = vec
        if plant_error is not None:
            overrides["plant_error"] = {**(spec.settings.get("plant_error") or {}), **plant_error}
            varied.update({f"plant_error.{k}": v for k, v in plant_error.items()})
        return PlannedRun(index, point, draw, spec.controllers[c], varied, overrides)

    def _typed(self, name: str, value: Any) -> Any:
        """A whole-number float (a linspace point) for an integer setting (``substeps``) as an int."""
        field = self.scenario.settings_model.model_fields.get(name)
        if field is not None and field.annotation is int and isinstance(value, float) and value.is_integer():
            return int(value)
        return value

    def checked(self, index: int) -> bool:
        """Whether :meth:`check_all` covers run ``index`` (it checks the first :data:`CHECKED_RUNS`)."""
        return 0 <= index < min(self.n_runs, CHECKED_RUNS)

    def check_all(self, limit: int = CHECKED_RUNS) -> list[str]:
        """Validate and build every run (the first ``limit``) before any work: a bad point is an error
        naming the setting and the run, not a failure half-way through.  Returns the gain-condition
        warnings, one line per distinct message (with the number of runs it concerns), so that a
        sweep reports them once instead of once per run."""
        import warnings

        from ..errors import GainConditionWarning

        seen: dict[str, list[int]] = {}
        settings, of = None, None
        for i in range(min(self.n_runs, limit)):
            planned = self.run(i)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", GainConditionWarning)
                try:
                    if (planned.point, planned.draw) != of:  # the controllers of one point and draw share its settings
                        settings, of = self.scenario.settings(planned.overrides), (planned.point, planned.draw)
                    self.scenario.build(settings, planned.controller)
                except ParameterError as exc:
                    raise ParameterError(exc.parameter, f"{exc.message} (run {i}: {planned.varied})") from None
            for w in caught:
                if issubclass(w.category, GainConditionWarning):
                    seen.setdefault(str(w.message), []).append(i)
        return [f"{msg} (in {len(runs)} run{'s' if len(runs) > 1 else ''}, first run {runs[0]})"
                for msg, runs in seen.items()]


__all__ = ["Expansion", "Grid", "ModelError", "PlannedRun", "RandomDimension", "SweepSpec", "load_spec", "parse_spec",
           "spec_hash", "spec_inputs"]
