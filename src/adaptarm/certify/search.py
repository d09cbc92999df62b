"""Gain search: the best tracking cost subject to the certified premises (issue 20, item 4).

Given a scenario, an adaptive law, a region (:mod:`adaptarm.certify.region`) and a cost (by default
the integral of ``e^2`` over the run, the metric ``ise``, summed over joints), :func:`search_gains`
tries every point of a stated grid of gains (or a seeded subset of it, within a budget of runs) and
returns the best *certified* candidate beside the best candidate of all (certified or not), with both
costs: what certainty costs in tracking.

How it works
------------
1. **Bounds once per mu.**  The bound ``S`` of ``sup ||X|| / ||z||`` (:mod:`adaptarm.certify.bound`)
   depends on the plant, the region and ``mu`` (through ``de = r - mu e``), and ``lmin(M)`` on the
   plant and the region only; neither depends on rho, kn, Kr or the adaptation gains.  So the search
   computes one ratio bound per value of ``mu`` and one inertia bound, and decides every candidate's
   premises with them (:func:`~adaptarm.certify.certificate.certificate_from_bounds`, the step
   :func:`~adaptarm.certify.certify` itself ends with): a candidate is *certified* only when every
   required premise of its certificate is (``Certificate.certified``), never otherwise.
2. **Simulations by the sweep engine.**  The chosen candidates are the ``points`` of one sweep
   (:func:`adaptarm.sweeps.parse_spec`, :func:`adaptarm.sweeps.run_sweep`) in
   ``OUT/sweep-<spec hash>``, so a search run again with the same grid resumes (finished chunks are
   reused) and another grid never overwrites it.  A run that diverges, or that the scenario refuses,
   has cost ``inf``, and the table says so.
3. **Budget.**  Without one, every grid point runs.  With ``budget = N`` smaller than the grid, the
   scenario's own gains run, then up to half the rest of the budget goes to certified candidates and
   the remainder to uncertified ones, each drawn at random with ``seed`` (certification is decided for
   every grid point first: it costs no run).

The default grid (:func:`default_grid`, around the scenario's settings): ``rho`` "auto" (the
scenario's rho, half the sampled bound, and the certified bound rounded up to 3 significant digits
times 1, 1.25, 1.6 and 2.5: values below the bound cannot be certified, values above it can), ``kn``
times 0.5, 1, 2, 4 and 16, ``Kr`` times 1 and 2; ``mu`` and the adaptation gains (``gamma_phi``,
``gamma_delta``) are searched only when asked for (each ``mu`` costs one more bound).

What it does not do: it searches a grid, not a continuum (the best certified point may sit on the
grid's edge: the result says so); it searches a constant rho (a ``zeta`` bounding function is refused);
and a certified candidate's run may start outside the region (thesis-ch4 starts 0.5 rad off the
trajectory), where the certificate says nothing about it: ``adaptarm verify --certificate`` checks a
run against the region.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from decimal import ROUND_CEILING, ROUND_HALF_EVEN, Decimal
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text, dumps_strict
from ..errors import GainConditionWarning, ParameterError
from . import premises as P
from .bound import RatioBound, ratio_bound
from .certificate import Certificate, certificate_from_bounds, versions
from .region import Region, region_from_scenario

FORMAT = "adaptarm-gain-search/1"
SEARCHABLE = ("mu", "rho", "kn", "kr", "gamma_phi", "gamma_delta")  # the order of the grid's product
SCALAR_GAINS = ("rho", "kn")
AUTO = "auto"
RHO_FACTORS = (1.0, 1.25, 1.6, 2.5)  # times the certified bound (rounded up): certifiable values of rho
RHO_BELOW = 0.5  # times the sampled bound: a value (3.29) cannot hold for
DEFAULT_FACTORS: dict[str, tuple[float, ...]] = {"kn": (0.5, 1.0, 2.0, 4.0, 16.0), "kr": (1.0, 2.0)}
INF = "inf"  # a cost of inf in JSON (the run diverged or was refused); a candidate not run has null


def _cost_names() -> tuple[tuple[str, ...], tuple[str, ...]]:
    from ..sweeps.execute import METRICS_PER_JOINT, METRICS_SCALAR

    return tuple(METRICS_PER_JOINT), tuple(METRICS_SCALAR)


def round_up(x: float, digits: int = 3) -> float:
    """``x > 0`` rounded up to ``digits`` significant digits (decimal, so 4.0174 -> 4.02, never below x)."""
    d = Decimal(repr(float(x)))
    exponent = d.adjusted() - digits + 1
    return float(d.quantize(Decimal(1).scaleb(exponent), rounding=ROUND_CEILING))


def round_sig(x: float, digits: int = 3) -> float:
    """``x`` rounded to ``digits`` significant digits (to nearest)."""
    d = Decimal(repr(float(x)))
    return float(d.quantize(Decimal(1).scaleb(d.adjusted() - digits + 1), rounding=ROUND_HALF_EVEN))


def _jsonable(name: str, value: Any) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"must be plain JSON values (numbers, lists, strings): {exc}"[:200]) from None


def _scaled(value: Any, factor: float) -> Any:
    if isinstance(value, list):
        return [round_sig(float(v) * factor, 6) for v in value]
    return round_sig(float(value) * factor, 6)


def _key(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


# -- the grid ------------------------------------------------------------------------------------------

def check_grid(grid: Mapping[str, Any] | None, controller: str, valid: Sequence[str], name: str = "grid") -> dict[str, Any]:
    """``grid`` validated: keys among :data:`SEARCHABLE` (and settings of the scenario), each value a
    non-empty list of values (``rho`` also ``"auto"``), no value twice.  Errors name ``name.KEY``."""
    out: dict[str, Any] = {}
    for key, values in (grid or {}).items():
        where = f"{name}.{str(key)[:60]}"
        if key not in SEARCHABLE:
            raise ParameterError(where, f"unknown gain {str(key)[:60]!r}; searchable gains: {', '.join(SEARCHABLE)}")
        if key not in valid:
            raise ParameterError(where, "is not a setting of this scenario")
        if key == "gamma_delta" and controller == "sac":
            raise ParameterError(where, "SAC estimates no effectiveness: gamma_delta does nothing in its runs")
        if key == "rho" and values == AUTO:
            out[key] = AUTO
            continue
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
            raise ParameterError(where, "expected a non-empty list of values" + (" (or 'auto')" if key == "rho" else ""))
        values = _jsonable(where, list(values))
        for v in values:
            scalar = isinstance(v, (int, float)) and not isinstance(v, bool)
            vector = isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            if not (scalar or (vector and key not in SCALAR_GAINS)):
                kind = "a number" if key in SCALAR_GAINS else "a number or a list of numbers (one per joint)"
                raise ParameterError(where, f"each value must be {kind}, got {str(v)[:60]!r}")
            if not all(math.isfinite(float(x)) and float(x) >= 0.0 for x in (v if isinstance(v, list) else [v])):
                raise ParameterError(where, f"each value must be finite and >= 0, got {v!r}"[:160])
        values = [[float(x) for x in v] if isinstance(v, list) else float(v) for v in values]  # 1 and 1.0: one value
        keys = [_key(v) for v in values]
        if len(set(keys)) != len(keys):
            raise ParameterError(where, "a value is listed twice")
        out[key] = values
    return out


def default_grid(base: Mapping[str, Any]) -> dict[str, Any]:
    """The default grid around the base settings' gains (module docstring)."""
    grid: dict[str, Any] = {"rho": AUTO}
    for key, factors in DEFAULT_FACTORS.items():
        grid[key] = [_scaled(base[key], f) for f in factors]
    return grid


def _auto_rho(base_rho: float, rb: RatioBound) -> list[float]:
    top = rb.upper if rb.upper is not None else rb.lower  # sampled arms: values above the sampled figure
    values = {float(base_rho), round_sig(RHO_BELOW * rb.lower, 3)} | {round_up(f * top, 3) for f in RHO_FACTORS}
    return sorted(values)


# -- the result ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Candidate:
    """One point of the grid: its gains, whether it is certified (and what is open), its run's cost."""

    index: int
    gains: dict[str, Any]
    reference: bool  # the scenario's own gains (with the settings given)
    certified: bool
    open_premises: tuple[str, ...]
    premises: dict[str, dict[str, Any]]
    simulated: bool = False
    cost: float = math.nan  # inf: diverged or refused; nan: not run (budget)
    outcome: str = "not run (budget)"
    metrics: dict[str, list[float]] = field(default_factory=dict)
    command: str = ""

    def to_dict(self) -> dict[str, Any]:
        cost: Any = None if not self.simulated else (INF if math.isinf(self.cost) else self.cost)
        return {"index": self.index, "gains": self.gains, "reference": self.reference, "certified": self.certified,
                "open_premises": list(self.open_premises), "premises": self.premises, "simulated": self.simulated,
                "cost": cost, "outcome": self.outcome, "metrics": self.metrics, "command": self.command}


def cost_from_json(value: Any) -> float:
    """A candidate's ``cost`` as written by :meth:`Candidate.to_dict` (``"inf"``, a number, or null: not run)."""
    if value == INF:
        return math.inf
    return math.nan if value is None else float(value)


@dataclass(frozen=True)
class SearchResult:
    """What :func:`search_gains` found (module docstring); :meth:`to_dict` is ``search.json``."""

    scenario: str
    controller: str
    settings: dict[str, Any]
    cost: str
    cost_definition: str
    grid: dict[str, Any]
    seed: int
    budget: int | None
    region: Region
    bounds: list[dict[str, Any]]
    candidates: tuple[Candidate, ...]
    certificate: Certificate | None  # of the best certified candidate
    notes: tuple[str, ...]
    wall_s: float
    sweep_folder: str | None

    def _best(self, keep: Callable[[Candidate], bool]) -> Candidate | None:
        ran = [c for c in self.candidates if c.simulated and keep(c) and math.isfinite(c.cost)]
        return min(ran, key=lambda c: (c.cost, c.index)) if ran else None

    @property
    def best_certified(self) -> Candidate | None:
        """The certified candidate of least finite cost (None: none ran, or every one diverged)."""
        return self._best(lambda c: c.certified)

    @property
    def best_overall(self) -> Candidate | None:
        """The candidate of least finite cost, certified or not (the best without the constraint)."""
        return self._best(lambda c: True)

    @property
    def reference(self) -> Candidate | None:
        return next((c for c in self.candidates if c.reference), None)

    def price(self) -> dict[str, Any]:
        """What certainty costs: the best certified cost against the best cost without the constraint."""
        cert, best = self.best_certified, self.best_overall
        if cert is None or best is None:
            return {"certified": None if cert is None else cert.cost, "overall": None if best is None else best.cost,
                    "difference": None, "ratio": None}
        return {"certified": cert.cost, "overall": best.cost, "difference": cert.cost - best.cost,
                "ratio": cert.cost / best.cost if best.cost > 0 else None}

    def to_dict(self) -> dict[str, Any]:
        def pick(c: Candidate | None) -> dict[str, Any] | None:
            return None if c is None else c.to_dict()

        simulated = sum(c.simulated for c in self.candidates)
        return {
            "format": FORMAT, "scenario": self.scenario, "controller": self.controller, "settings": self.settings,
            "cost": {"name": self.cost, "definition": self.cost_definition},
            "grid": self.grid, "seed": self.seed, "budget": self.budget,
            "candidates_total": len(self.candidates), "candidates_run": simulated,
            "candidates_certified": sum(c.certified for c in self.candidates),
            "best_certified": pick(self.best_certified), "best_overall": pick(self.best_overall),
            "reference": pick(self.reference), "price_of_certainty": self.price(),
            "region": self.region.to_dict(), "bounds": self.bounds,
            "certificate": None if self.certificate is None else self.certificate.to_dict(),
            "candidates": [c.to_dict() for c in self.candidates], "notes": list(self.notes),
            "versions": versions(), "wall_s": self.wall_s, "sweep_folder": self.sweep_folder,
            "what_is_certified": ("a candidate is 'certified' when every required premise of its certificate is "
                                  "(adaptarm.certify: ball arithmetic or exact rationals over the region); the costs are "
                                  "from simulated runs, which may start outside the region"),
        }

    def write(self, folder: str | Path) -> Path:
        """``folder/search.json`` (atomically) and, when there is a certified best, its
        ``folder/certificate.json``; returns the path of ``search.json``."""
        folder = Path(folder)
        if self.certificate is not None:
            self.certificate.write(folder)
        else:  # a certificate left by an earlier search in this folder is not this one's
            (folder / "certificate.json").unlink(missing_ok=True)
        path = folder / "search.json"
        atomic_write_text(path, dumps_strict(self.to_dict(), indent=2) + "\n")
        return path


# -- the search ------------------------------------------------------------------------------------------

def _premise_summary(cert: Certificate) -> dict[str, dict[str, Any]]:
    return {p.name: {"status": p.status, "margin": p.margin, "required": p.required} for p in cert.premises}


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ParameterError(name, f"must be an integer >= 1, got {value!r}")
    return int(value)


def _choose(cands: list[Candidate], budget: int | None, seed: int) -> tuple[set[int], str]:
    """Which candidates run (module docstring, item 3), and how they were chosen."""
    if budget is None or budget >= len(cands):
        return {c.index for c in cands}, f"every grid point runs ({len(cands)})"
    rng = np.random.default_rng(seed)
    chosen = {c.index for c in cands if c.reference}
    left = budget - len(chosen)
    certified = [c.index for c in cands if c.certified and c.index not in chosen]
    other = [c.index for c in cands if not c.certified and c.index not in chosen]
    n_cert = min(len(certified), (left + 1) // 2)
    n_other = min(len(other), left - n_cert)
    n_cert = min(len(certified), left - n_other)
    for pool, k in ((certified, n_cert), (other, n_other)):
        if k > 0:
            chosen |= {int(i) for i in rng.choice(pool, size=k, replace=False)}
    return chosen, (f"{len(chosen)} of {len(cands)} grid points run (budget {budget}, seed {seed}): the scenario's gains, "
                    f"{n_cert} of {len(certified)} certified and {n_other} of {len(other)} uncertified, drawn at random")


def _edge_notes(best: Candidate, grid: dict[str, list[Any]]) -> list[str]:
    notes = []
    for key, values in grid.items():
        if len(values) < 2 or key not in best.gains:
            continue
        at = [_key(v) for v in values].index(_key(best.gains[key])) if _key(best.gains[key]) in map(_key, values) else None
        if at in (0, len(values) - 1):
            notes.append(f"the best certified {key} = {best.gains[key]} is the {'first' if at == 0 else 'last'} value of its "
                         "grid: a wider grid may do better")
    return notes


def search_gains(
    scenario: Any, controller: str, *, settings: Mapping[str, Any] | None = None,
    region: Region | Mapping[str, Any] | None = None, grid: Mapping[str, Any] | None = None, budget: int | None = None,
    cost: str = "ise", seed: int = 0, horizon: float | None = None, out: str | Path | None = None, workers: int = 1,
    rel_tol: float = 0.05, max_boxes: int = 20000, bound_cache: dict[Any, RatioBound] | None = None,
    progress: Callable[[str], None] | None = None, **bound_options: Any,
) -> SearchResult:
    """Search the gains for the best ``cost`` subject to the certified premises (module docstring).

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (or its name).
    controller : str
        An adaptive law: ``sac``, ``bac`` or ``pac``.
    settings : dict, optional
        ``--set`` style overrides of the scenario's settings (plant, trajectory, ``t_final``, the gains
        that are not searched); a searched gain may not be set here too.
    region : Region or dict, optional
        The region, or overrides of the scenario's default region (as for :func:`~adaptarm.certify.certify`).
    grid : dict, optional
        Gain name -> list of values (a number, or for ``kr``, ``mu``, ``gamma_phi``, ``gamma_delta`` one
        number per joint); ``rho`` may be ``"auto"``.  Gains not given take the default grid's values
        (:func:`default_grid`; ``mu`` and the adaptation gains: the settings' value only).
    budget : int, optional
        At most this many runs (>= 1; default: the whole grid).
    cost : str
        A metric of the sweep table, summed over joints where it is per joint (default ``ise``: the
        integral of e^2 over the run); with ``metrics_from`` set, its window's value.
    seed : int
        Seed of the budget's draws and of the bounds' sampling (>= 0).
    horizon : float, optional
        Span [s] of the default trajectory box (default ``t_final``).
    out : path, optional
        Folder of the sweep (``OUT/sweep-<hash>``, resumable); default: a temporary folder, removed after.
    workers : int
        Processes of the sweep (>= 1; default 1: one run of thesis-ch4 takes well under a second).
    rel_tol, max_boxes, **bound_options
        Passed to :func:`~adaptarm.certify.bound.ratio_bound`.
    bound_cache : dict, optional
        Ratio bounds already computed (keyed by mu, region and options), shared between searches (BAC and
        PAC of one scenario have the same X); filled as the search goes.
    progress : callable, optional
        Told what the search is doing (one line at a time).

    Raises
    ------
    ParameterError
        Bad input, naming it (``grid.kn``, ``budget``, ``cost``, a setting).
    """
    from ..laws.controllers import AdaptiveController
    from ..scenarios.registry import get_scenario
    from ..sweeps import parse_spec, run_sweep
    from ..sweeps.spec import spec_hash

    started = time.perf_counter()
    say = progress or logging.getLogger("adaptarm.certify").info  # the CLI shows adaptarm's INFO lines on stderr
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    try:
        scenario.check_controller(controller)
    except ParameterError as exc:
        raise ParameterError("controller", exc.message) from None
    budget = None if budget is None else _positive_int("budget", budget)
    workers = _positive_int("workers", workers)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError("seed", f"must be an integer >= 0, got {seed!r}")
    per_joint, scalar = _cost_names()
    if cost not in per_joint + scalar:
        raise ParameterError("cost", f"unknown metric {str(cost)[:60]!r}; one of {', '.join(per_joint + scalar)}")
    overrides = _jsonable("settings", dict(settings or {}))
    if overrides.get("zeta") is not None:
        raise ParameterError("zeta", "the search varies a constant rho: leave zeta out")
    valid = [k for k in scenario.settings_model.model_fields if k not in scenario.fixed_settings()]
    given = check_grid(grid, controller, valid)
    clash = sorted(set(given) & set(overrides))
    if clash:
        raise ParameterError(clash[0], "is both set and searched (grid): give it in one place")
    base_settings = scenario.settings(overrides)
    base = base_settings.model_dump(mode="json")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainConditionWarning)  # the premises state (3.37) for every candidate
        base_setup = scenario.build(base_settings, controller)
    if not isinstance(base_setup.controller, AdaptiveController):
        raise ParameterError("controller", f"{controller!r} has no stability argument to certify; use sac, bac or pac")
    if not isinstance(region, Region):
        region = region_from_scenario(scenario, controller, settings=base_settings, overrides=region, horizon=horizon)
    if region.n_joints != base_setup.model.n_joints:
        raise ParameterError("region", f"has {region.n_joints} joints, the arm {base_setup.model.n_joints}")
    full = {**{k: v for k, v in default_grid(base).items() if k in valid}, **given}
    for key in ("mu", "gamma_phi", "gamma_delta"):  # searched only when asked for
        full.setdefault(key, [base[key]])
    if controller == "sac":
        full.pop("gamma_delta", None)
    order = [k for k in SEARCHABLE if k in full]

    # bounds: one ratio bound per mu, one inertia bound (neither depends on the other gains)
    cache = bound_cache if bound_cache is not None else {}
    options = {"rel_tol": rel_tol, "max_boxes": max_boxes, "seed": seed, **bound_options}
    inertia = P.inertia_bound(base_setup.model, region, seed=seed)
    bounds: dict[str, tuple[RatioBound, Any]] = {}
    own_mu = [] if _key(base["mu"]) in map(_key, full["mu"]) else [base["mu"]]  # the scenario's gains run too
    for mu in [*full["mu"], *own_mu]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainConditionWarning)
            try:
                setup_mu = scenario.build(scenario.settings({**overrides, "mu": mu}), controller)
            except ParameterError as exc:
                raise ParameterError(f"grid.mu ({exc.parameter})", exc.message) from None
        plant = {k: v for k, v in base.items() if k not in SEARCHABLE}  # what X depends on besides mu and the region
        key = (scenario.name, _key(np.asarray(setup_mu.controller.mu).tolist()), region, _key(plant),
               json.dumps(options, sort_keys=True, default=repr))
        if key not in cache:
            say(f"bound of ||X||/||z|| for mu = {mu}")
            cache[key] = ratio_bound(setup_mu.model, setup_mu.controller.mu, region, **options)
        bounds[_key(mu)] = (cache[key], setup_mu.controller.mu)
    resolved: dict[str, Any] = {k: v for k, v in full.items() if k != "rho"}
    if full["rho"] == AUTO:
        resolved["rho"] = {_key(mu): _auto_rho(float(base["rho"]), bounds[_key(mu)][0]) for mu in full["mu"]}
    else:
        resolved["rho"] = full["rho"]

    # the candidates: the grid's product (mu outer), then the scenario's own gains if the grid misses them
    points: list[dict[str, Any]] = []
    for mu in full["mu"]:
        rhos = resolved["rho"][_key(mu)] if isinstance(resolved["rho"], dict) else resolved["rho"]
        lists = [[mu] if k == "mu" else rhos if k == "rho" else full[k] for k in order]
        points += [dict(zip(order, combo, strict=True)) for combo in itertools.product(*lists)]
    own = {k: base[k] for k in order}
    seen = [_key(p) for p in points]
    if _key(own) not in seen:
        points.append(own)
    say(f"deciding the premises of {len(points)} candidates")
    cands: list[Candidate] = []
    for i, gains in enumerate(points):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainConditionWarning)
            try:
                s = scenario.settings({**overrides, **gains})
            except ParameterError as exc:
                raise ParameterError(f"grid ({exc.parameter})", f"{exc.message} (candidate {gains})"[:400]) from None
            setup = scenario.build(s, controller)
        rb, mu_used = bounds[_key(gains["mu"])]
        if not np.array_equal(np.asarray(setup.controller.mu), np.asarray(mu_used)):
            raise RuntimeError(f"candidate {i}: its mu is not the one its bound was computed for")  # a bookkeeping bug
        cert = certificate_from_bounds(scenario, controller, s, setup, region, rb, inertia)
        cands.append(Candidate(index=i, gains=gains, reference=_key(gains) == _key(own), certified=cert.certified,
                               open_premises=tuple(f"{p.name}: {p.status}" for p in cert.open_premises),
                               premises=_premise_summary(cert)))
    chosen, how = _choose(cands, budget, seed)
    notes = [how]

    # the runs: one sweep whose points are the chosen candidates
    run_list = [c for c in cands if c.index in chosen]
    fixed_keys = set(order)
    spec = parse_spec({"scenario": scenario.name, "controllers": [controller],
                       "settings": {k: v for k, v in overrides.items() if k not in fixed_keys},
                       "points": [c.gains for c in run_list], "seed": int(seed), "chunk_size": 20, "metric": cost})
    tmp = tempfile.TemporaryDirectory(prefix="adaptarm-search-") if out is None else None
    root = Path(tmp.name) if tmp is not None else Path(out)  # type: ignore[arg-type]
    folder = root / f"sweep-{spec_hash(spec)}"
    say(f"running {len(run_list)} candidates (sweep in {folder})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainConditionWarning)
            table_path, _ = run_sweep(spec, folder, workers=workers, note=notes.append)
        import pandas as pd

        table = pd.read_parquet(table_path)
    finally:
        if tmp is not None:
            tmp.cleanup()
    window = base.get("metrics_from") is not None
    prefix = "window_" if window else ""
    n = base_setup.model.n_joints
    done: dict[int, Candidate] = {}
    if len(table) != len(run_list):
        raise RuntimeError(f"the sweep has {len(table)} rows for {len(run_list)} candidates")
    for _, row in table.iterrows():
        cand = run_list[int(row["point"])]  # the sweep's point k is the k-th candidate run
        metrics: dict[str, list[float]] = {}
        if bool(row["diverged"]):
            value, outcome = math.inf, (f"diverged at t = {float(row['diverged_time']):.4g} s ({row['diverged_signal']}): "
                                        "cost inf")
        elif str(row["error"]):
            value, outcome = math.inf, f"refused: {str(row['error'])[:160]}: cost inf"
        else:
            cols = [f"{prefix}{cost}{j + 1}" for j in range(n)] if cost in per_joint else [f"{prefix}{cost}"]
            value = float(sum(float(row[c]) for c in cols))
            value = value if math.isfinite(value) else math.inf
            outcome = "ok" if math.isfinite(value) else "non-finite metric: cost inf"
            metrics = {name: [float(row[f"{name}{j + 1}"]) for j in range(n)] for name in ("ise", "ist")}
        done[cand.index] = replace(cand, simulated=True, cost=value, outcome=outcome, metrics=metrics,
                                   command=str(row["command"]))
    final = tuple(done.get(c.index, c) for c in cands)
    result_notes = list(notes)
    if window:
        result_notes.append(f"cost over the metrics window (metrics_from = {base['metrics_from']})")
    result = SearchResult(scenario=scenario.name, controller=controller, settings=overrides, cost=cost,
                          cost_definition=_definition(cost, per_joint, window), grid=_stated(resolved), seed=int(seed),
                          budget=budget, region=region, bounds=[_bound_summary(mu, bounds[_key(mu)][0]) for mu in full["mu"]],
                          candidates=final, certificate=None, notes=(), wall_s=0.0,
                          sweep_folder=None if tmp is not None else str(folder))
    best = result.best_certified
    certificate = None
    if best is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainConditionWarning)
            s = scenario.settings({**overrides, **best.gains})
            certificate = certificate_from_bounds(scenario, controller, s, scenario.build(s, controller), region,
                                                  bounds[_key(best.gains["mu"])][0], inertia)
        result_notes += _edge_notes(best, {k: (resolved["rho"][_key(best.gains["mu"])] if k == "rho" and
                                               isinstance(resolved["rho"], dict) else full[k]) for k in order})
    elif any(c.certified for c in final):
        ran = [c for c in final if c.certified and c.simulated]
        result_notes.append("no certified candidate ran (budget)" if not ran else
                            f"every certified candidate that ran diverged ({len(ran)})")
    else:
        opened = sorted({p for c in final for p in c.open_premises})
        result_notes.append("no candidate is certified; open premises: " + "; ".join(opened))
    result_notes += _outside_note(base_setup, region)
    return replace(result, certificate=certificate, notes=tuple(result_notes), wall_s=time.perf_counter() - started)


def _definition(cost: str, per_joint: tuple[str, ...], window: bool) -> str:
    what = {"ise": "integral of e_i^2 over the run [rad^2 s]", "ist": "integral of tau_i^2 (commanded) [N^2 m^2 s]"}
    base = what.get(cost, f"the run's metric {cost!r}")
    return (f"sum over joints of {base}" if cost in per_joint else base) + (" (metrics window)" if window else "")


def _stated(resolved: dict[str, Any]) -> dict[str, Any]:
    out = dict(resolved)
    if isinstance(out.get("rho"), dict):
        out["rho"] = {"auto": {f"mu = {k}": v for k, v in out["rho"].items()}}
    return out


def _bound_summary(mu: Any, rb: RatioBound) -> dict[str, Any]:
    return {"mu": mu, "status": rb.status, "upper": rb.upper, "lower": rb.lower, "gap": rb.gap, "boxes": rb.boxes,
            "reason": rb.reason, "wall_s": rb.wall_s}


def _outside_note(setup: Any, region: Region) -> list[str]:
    """Whether the runs start outside the region's error box (then the certificate says nothing about their start)."""
    try:
        qd0 = np.asarray(setup.trajectory.evaluate_many(np.array([0.0]))[0][0], dtype=float)
        q0 = np.asarray(setup.q0, dtype=float)
    except (AttributeError, IndexError, TypeError, ValueError):
        return []
    e0 = qd0 - q0
    out = [i for i, (lo, hi) in enumerate(region.e) if not lo <= e0[i] <= hi]
    if not out:
        return []
    return [f"the runs start outside the region (e[{out[0]}] = {e0[out[0]]:.4g} rad at t = 0, region "
            f"[{region.e[out[0]][0]:g}, {region.e[out[0]][1]:g}]): the certificate covers a run only while it is inside "
            "(adaptarm verify --certificate says when it enters and leaves)"]
