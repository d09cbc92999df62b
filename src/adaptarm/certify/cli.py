"""The ``adaptarm certify`` command and ``adaptarm verify --certificate`` (wired in :mod:`adaptarm.cli`).

``adaptarm certify SCENARIO --controller LAW [--set KEY=VALUE ...] [--region FILE.toml] [--out DIR]``

- ``--set`` takes the scenario's settings as ``run`` does (gains, plant, ``rate_hz``); a key
  ``region.NAME`` sets one entry of the region instead (``--set region.e=0.05``, ``--set
  region.qd=[[-1,1],[-1.5,1.5]]``), after those of ``--region FILE.toml`` (a ``[region]`` table or a
  file of region keys), after the scenario's default region.
- Writes ``DIR/certificate.json`` atomically (default ``out/certify-SCENARIO-CONTROLLER``), prints a
  table of the premises, and exits 0 when every required premise is certified, 1 when one fails, is
  undecided or is only sampled (the last lines say which), 2 on bad input.

``adaptarm certify SCENARIO --controller LAW --search [--grid GAIN=V1,V2,...] [--budget N] [--cost METRIC]
[--workers N] [--seed S]`` searches the gains instead (:func:`adaptarm.certify.search.search_gains`):

- ``--grid`` gives one gain's values (repeatable; gains: rho, kn, kr, mu, gamma_phi, gamma_delta; ``rho=auto``;
  per-joint values nested, ``kr=[[0.55,0.6],[1.1,1.2]]``); the gains not given take the default grid;
- writes ``DIR/search.json`` (default ``out/certify-search-SCENARIO-CONTROLLER``), the best certified
  candidate's ``DIR/certificate.json`` and the runs' sweep ``DIR/sweep-<hash>``; prints the best certified
  gains beside the best of all, with both costs, and exits 0 when a certified candidate ran with a finite
  cost, 1 when none did, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from .._io import dumps_strict
from ..errors import ParameterError
from . import premises as P
from .certificate import Certificate, certify, load_certificate
from .check import check_matches, check_run

EXIT_OK, EXIT_NOT_CERTIFIED = 0, 1
REGION_PREFIX = "region."
_COLOURS = {P.CERTIFIED: "green", P.NOT_APPLICABLE: "green", P.FAILS: "red", P.UNDECIDED: "yellow", P.SAMPLED: "yellow"}


def split_assignments(items: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--set`` items parsed, then split into the scenario's settings and the region's entries."""
    from ..scenarios import parse_assignments

    parsed = parse_assignments(items)
    settings = {k: v for k, v in parsed.items() if not k.startswith(REGION_PREFIX)}
    region = {k[len(REGION_PREFIX):]: v for k, v in parsed.items() if k.startswith(REGION_PREFIX)}
    if "" in region:
        raise ParameterError("--set region.", "expected region.KEY=VALUE with KEY one of qd, dqd, ddqd, e, r, delta_hat, delta")
    return settings, region


def _options(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.rel_tol) and args.rel_tol > 0):
        raise ParameterError("--rel-tol", f"must be a finite number > 0, got {args.rel_tol}")
    if args.max_boxes < 1:
        raise ParameterError("--max-boxes", f"must be an integer >= 1, got {args.max_boxes}")
    if args.seed < 0:
        raise ParameterError("--seed", f"must be >= 0, got {args.seed}")
    if args.horizon is not None and not (math.isfinite(args.horizon) and args.horizon > 0):
        raise ParameterError("--horizon", f"must be a finite number > 0, got {args.horizon}")


def _number(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def print_certificate(cert: Certificate, out: Console, print_table: Callable[..., None]) -> None:
    """The premises as a table, then the bound, the verdict and what is open."""
    rows = []
    for p in cert.premises:
        colour = _COLOURS[p.status]
        rows.append([escape(p.name + ("" if p.required else " (info)")), f"[{colour}]{escape(p.status)}[/]", _number(p.value),
                     _number(p.threshold), _number(p.margin), escape(p.statement)])
    print_table(out, f"certificate: {cert.scenario} / {cert.controller.upper()}",
                [("premise", "name"), ("status", "name"), ("value", "number"), ("threshold", "number"), ("margin", "number"),
                 ("what", "text")], rows, keep=2)
    rb = cert.ratio_bound
    if rb.get("upper") is not None:
        out.print(f"sup ||X||/||z||: certified <= {rb['upper']:.4g}, sampled >= {rb['lower']:.4g} (gap {100 * rb['gap']:.3g} %, "
                  f"{rb['boxes']} boxes)", markup=False)
    else:
        out.print(f"sup ||X||/||z||: sampled >= {rb['lower']:.4g}, not certified ({rb['reason']})", markup=False)
    out.print(f"verdict: {cert.verdict} ({cert.wall_s:.1f} s)", markup=False)
    for p in cert.open_premises:
        out.print(f"  {p.name}: {p.status}: {p.detail}", markup=False)


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:80]


SEARCH_OPTIONS = ("grid", "budget", "cost", "workers")


def run_certify(args: argparse.Namespace, out: Console, print_table: Callable[..., None],
                check_writable: Callable[[str, Path], None]) -> int:
    """``adaptarm certify`` (module docstring); returns the exit code."""
    from ..scenarios import get_scenario
    from .region import region_table_from_toml

    _options(args)
    if getattr(args, "search", False):
        return run_search(args, out, print_table, check_writable)
    for name in SEARCH_OPTIONS:
        if getattr(args, name, None) not in (None, []):
            raise ParameterError(f"--{name}", "applies to a gain search only: add --search")
    scenario = get_scenario(args.scenario)
    try:
        scenario.check_controller(args.controller)
    except ParameterError as exc:
        raise ParameterError("--controller", exc.message) from None
    assignments, region_items = split_assignments(args.assignments)
    settings = scenario.settings(assignments)
    overrides: dict[str, Any] = {}
    if args.region is not None:
        overrides.update(region_table_from_toml(args.region, "--region"))
    overrides.update(region_items)
    folder = args.out if args.out is not None else Path("out") / f"certify-{_safe_name(scenario.name)}-{_safe_name(args.controller)}"
    check_writable("--out", folder)  # before the work, not after it
    cert = certify(scenario, args.controller, settings=settings, region=overrides, horizon=args.horizon,
                   rel_tol=args.rel_tol, max_boxes=args.max_boxes, seed=args.seed)
    path = cert.write(folder)
    if args.json:
        print(dumps_strict({**cert.to_dict(), "path": str(path)}))
    else:
        print_certificate(cert, out, print_table)
        out.print(f"wrote {path}", markup=False)
    return EXIT_OK if cert.certified else EXIT_NOT_CERTIFIED


def matching_certificate(scenario: Any, settings: Any, controller: str, path: Path) -> Certificate:
    """The certificate at ``path``, refused (ParameterError naming ``--certificate``) unless it is for this
    scenario, law and closed loop."""
    import json

    cert = load_certificate(path)
    setup = scenario.build(settings, controller)
    gains = json.loads(dumps_strict(setup.controller.settings()))
    check_matches(cert, scenario.name, controller, settings.model_dump(mode="json"), gains)
    return cert


def certificate_checks(scenario: Any, settings: Any, controller: str, cert: Certificate, horizon: float) -> list[Any]:
    """``verify --certificate``: run ``horizon`` seconds and check the run against ``cert``
    (:func:`adaptarm.certify.check.check_run`)."""
    update: dict[str, Any] = {"t_final": float(horizon)}
    if getattr(settings, "metrics_from", None) is not None:
        update["metrics_from"] = None  # a window past the shorter run's end is not this check's business
    short = settings.model_copy(update=update)
    result = scenario.run(short, controller)
    return check_run(cert, result, scenario.build(short, controller))


# -- the gain search (issue 20, item 4) ---------------------------------------------------------------

def parse_grid(items: list[str]) -> dict[str, Any]:
    """``--grid GAIN=V1,V2,...`` items as ``{gain: [values]}`` (a single value is a list of one; ``rho=auto``)."""
    from ..scenarios.base import parse_value

    grid: dict[str, Any] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key or not text.strip():
            raise ParameterError("--grid", f"expected GAIN=V1,V2,..., got {item[:60]!r}")
        if key in grid:
            raise ParameterError(f"--grid {key[:60]}", "given twice (each gain once)")
        value = parse_value(text.strip(), f"--grid {key[:60]}")
        grid[key] = value if value == "auto" or isinstance(value, list) else [value]
    return grid


def _option_name(parameter: str) -> str:
    """A search error's parameter as the command line spells it (``grid.kn`` -> ``--grid kn``)."""
    if parameter.startswith("grid.") or parameter.startswith("grid ("):
        return "--grid " + parameter[5:].strip()
    return f"--{parameter}" if parameter in ("budget", "cost", "workers", "seed") else parameter


def _gains_text(gains: dict[str, Any], varied: list[str]) -> str:
    return ", ".join(f"{k}={v}" for k, v in gains.items() if k in varied)


def print_search(result: Any, out: Console, print_table: Callable[..., None], top: int = 10) -> None:
    """The best certified candidate beside the best of all and the scenario's gains, then the ``top``
    cheapest runs, what certainty costs, the bounds and the notes."""
    import math

    grid = result.grid
    varied = [k for k, v in grid.items() if k == "rho" or (isinstance(v, list) and len(v) > 1)]

    def row(role: str, c: Any) -> list[str]:
        cost = "-" if not c.simulated else ("inf" if math.isinf(c.cost) else f"{c.cost:.5g}")
        status = "[green]certified[/]" if c.certified else "[red]not certified[/]"
        why = "; ".join(c.open_premises) if c.open_premises else "every required premise certified"
        return [escape(role), escape(_gains_text(c.gains, varied)), status, cost, escape(why), escape(c.outcome)]

    columns = [("", "name"), ("gains", "text"), ("certificate", "name"), (result.cost, "number"), ("open premises", "text"),
               ("run", "text")]
    rows = []
    for role, c in (("best certified", result.best_certified), ("best of all", result.best_overall),
                    ("scenario's gains", result.reference)):
        if c is not None:
            rows.append(row(role, c))
    print_table(out, f"gain search: {result.scenario} / {result.controller.upper()}", columns, rows, keep=2)
    ran = sorted((c for c in result.candidates if c.simulated), key=lambda c: (c.cost, c.index))
    print_table(out, f"the {min(top, len(ran))} cheapest of {len(ran)} runs", columns,
                [row(f"#{i + 1}", c) for i, c in enumerate(ran[:top])], keep=2)
    price = result.price()
    if price["difference"] is not None:
        out.print(f"what certainty costs: {result.cost} {price['certified']:.5g} (certified) against {price['overall']:.5g} "
                  f"(best of all): {price['difference']:+.3g}" + (f", x{price['ratio']:.3f}" if price["ratio"] else ""),
                  markup=False)
    for b in result.bounds:
        up = "-" if b["upper"] is None else f"{b['upper']:.4g}"
        out.print(f"sup ||X||/||z|| at mu = {b['mu']}: {b['status']}, <= {up}, sampled >= {b['lower']:.4g}", markup=False)
    for note in result.notes:
        out.print(f"note: {note}", markup=False)


def run_search(args: argparse.Namespace, out: Console, print_table: Callable[..., None],
               check_writable: Callable[[str, Path], None]) -> int:
    """``adaptarm certify --search`` (module docstring); returns the exit code."""
    from ..scenarios import get_scenario
    from .region import region_table_from_toml
    from .search import search_gains

    scenario = get_scenario(args.scenario)
    try:
        scenario.check_controller(args.controller)
    except ParameterError as exc:
        raise ParameterError("--controller", exc.message) from None
    grid = parse_grid(args.grid)
    if args.budget is not None and args.budget < 1:
        raise ParameterError("--budget", f"must be an integer >= 1 (runs), got {args.budget}")
    if args.workers is not None and args.workers < 1:
        raise ParameterError("--workers", f"must be an integer >= 1, got {args.workers}")
    assignments, region_items = split_assignments(args.assignments)
    overrides: dict[str, Any] = {}
    if args.region is not None:
        overrides.update(region_table_from_toml(args.region, "--region"))
    overrides.update(region_items)
    folder = args.out if args.out is not None else (
        Path("out") / f"certify-search-{_safe_name(scenario.name)}-{_safe_name(args.controller)}")
    check_writable("--out", folder)
    try:
        result = search_gains(scenario, args.controller, settings=assignments, region=overrides, grid=grid,
                              budget=args.budget, cost=args.cost or "ise", seed=args.seed, horizon=args.horizon, out=folder,
                              workers=args.workers or 1, rel_tol=args.rel_tol, max_boxes=args.max_boxes)
    except ParameterError as exc:
        raise ParameterError(_option_name(exc.parameter), exc.message) from None
    path = result.write(folder)
    if args.json:
        print(dumps_strict({**result.to_dict(), "path": str(path)}))
    else:
        print_search(result, out, print_table)
        out.print(f"wrote {path}" + (f" and {folder / 'certificate.json'}" if result.certificate is not None else ""),
                  markup=False)
    return EXIT_OK if result.best_certified is not None else EXIT_NOT_CERTIFIED
