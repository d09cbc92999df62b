"""Table 4.1 under certified gains: the "certified gains" columns of ``adaptarm reproduce`` (issue 20, item 5).

For BAC and PAC, a coarse gain search (:func:`adaptarm.certify.search.search_gains`, grid
:data:`GRID`) over the chapter 4 runs' own settings finds the cheapest candidate whose every required
premise is certified over the default region; its run's four Table 4.1 figures (the error and
commanded-torque integrals) fill the column.  SAC gets none: its proof (section 3.1) assumes
``Lambda = I`` (delta = 0), and the chapter 4 plant has delta = -0.75, so its effectiveness premise
fails for every choice of gains ("not certifiable"; the premise is computed, not assumed).

The whole answer is one artifact, ``ch4/certified-gains.json``, kept in the report's artifact cache
(:mod:`.artifacts`) under a key of the settings, the grid, the seed and the package's source: a second
``reproduce`` with nothing new reads that file and runs nothing.  The searches' sweeps live in
``ch4/certified-search-LAW/`` (resumable).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from .._io import dumps_strict, loads_json_text, read_regular_bytes
from .artifacts import ArtifactCache
from .common import derived_key

ARTIFACT = "ch4/certified-gains.json"
KIND = "certified gains"
LAWS = ("bac", "pac")
# coarse: rho "auto" (5 values around the certified bound), kn x (0.5, 1, 2, 4, 16), Kr x (1, 2): 51 runs per law
GRID: dict[str, Any] = {}  # the search's default grid (adaptarm.certify.search.default_grid)
SEED = 0
BOUND_OPTIONS: dict[str, Any] = {"rel_tol": 0.05, "samples": 1000, "starts": 8}  # the sampled figure is informative only
MAX_BYTES = 64 * 1024**2


def _compute(root: Path, overrides: dict[str, Any]) -> dict[str, Any]:
    """Run the searches (BAC, PAC, one bound shared) and SAC's effectiveness premise."""
    from ..certify import premises as P
    from ..certify.region import region_from_scenario
    from ..certify.search import search_gains
    from ..scenarios import get_scenario

    scenario = get_scenario("thesis-ch4")
    shared: dict[Any, Any] = {}
    out: dict[str, Any] = {"grid": GRID or "default", "seed": SEED, "bound_options": BOUND_OPTIONS}
    for law in LAWS:
        result = search_gains(scenario, law, settings=overrides, grid=GRID, seed=SEED, out=root / "ch4" / f"certified-search-{law}",
                              bound_cache=shared, **BOUND_OPTIONS)
        result.write(root / "ch4" / f"certified-search-{law}")
        out[law] = result.to_dict()
    settings = scenario.settings(overrides)
    region = region_from_scenario(scenario, "sac", settings=settings)
    premise = P.effectiveness_premise(scenario.build(settings, "sac").controller, region)
    out["sac"] = {"certifiable": premise.holds, "premise": premise.to_dict(),
                  "why": "SAC's proof (section 3.1) assumes Lambda = I (delta = 0): no gain changes that"}
    return out


def certified_gains(root: Path, overrides: dict[str, Any], cache: ArtifactCache) -> dict[str, Any]:
    """The searches' answer for the chapter 4 settings ``overrides`` (the report's ``--set`` values and
    its trace decimation), made once and then read from the artifact cache (module docstring)."""
    from ..scenarios import get_scenario

    settings = get_scenario("thesis-ch4").settings(dict(overrides))
    key = derived_key("thesis-ch4", settings, "certified-gains-search", grid=GRID, seed=SEED, bound=BOUND_OPTIONS,
                      laws=list(LAWS))
    path = cache.file(ARTIFACT, KIND, key,
                      lambda: (dumps_strict(_compute(Path(root), dict(overrides)), indent=1, sort_keys=True) + "\n").encode())
    return loads_json_text(read_regular_bytes(path, MAX_BYTES))


def table_values(answer: dict[str, Any]) -> dict[str, list[float] | None]:
    """The four Table 4.1 figures (int e1^2, int e2^2, int tau1^2, int tau2^2) under each law's best
    certified gains (None: no certified candidate ran with a finite cost; SAC: not certifiable)."""
    out: dict[str, list[float] | None] = {"sac": None}
    for law in LAWS:
        best = answer[law].get("best_certified")
        out[law] = None if best is None else [*best["metrics"]["ise"], *best["metrics"]["ist"]]
    return out


def _gains(c: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {json.dumps(c['gains'][k])}" for k in ("rho", "kn", "kr"))


def _cost(c: dict[str, Any] | None) -> str:
    if c is None or c.get("cost") is None:
        return "not run"
    return "inf (diverged)" if c["cost"] == "inf" else f"{c['cost']:.4g}"


def markdown(answer: dict[str, Any]) -> list[str]:
    """The paragraph under Table 4.1 that says what the certified columns are."""
    lines = ["### The certified-gains columns", ""]
    region = answer["pac"]["region"]
    e = region["e"][0][1]
    r = region["r"][0][1]
    lines.append(
        "The columns *certified gains* are the chapter 4 runs under the cheapest gains for which every required premise "
        "of the stability argument is certified over the default region (the trajectory's range over the run, padded; "
        f"|e_i| <= {e:g} rad, |r_i| <= {r:g} rad/s; delta and delta_hat inside the estimator's bounds), found by a coarse "
        "search (`adaptarm certify thesis-ch4 --controller LAW --search`; README, *Certified gains*): rho from the "
        "certified bound, kn and Kr on a grid around the thesis's, cost the integral of e1^2 + e2^2 over the run, seed "
        f"{answer['seed']}. The searches are in `ch4/certified-search-bac/` and `ch4/certified-search-pac/` "
        "(`search.json`, the best gains' `certificate.json`).")
    lines.append("")
    rows = ["| law | certified gains | their cost | the thesis's gains' cost (certified?) | best of all candidates | "
            "what certainty costs | runs, certified / grid |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for law in LAWS:
        s = answer[law]
        best, ref, overall = s.get("best_certified"), s.get("reference"), s.get("best_overall")
        price = s["price_of_certainty"]
        diff = "-" if price["difference"] is None else f"{price['difference']:+.3g}"
        ref_text = "-" if ref is None else f"{_cost(ref)} ({'certified' if ref['certified'] else '; '.join(ref['open_premises'])})"
        rows.append(f"| {law.upper()} | {'none' if best is None else _gains(best)} | {_cost(best)} | {ref_text} | "
                    f"{'-' if overall is None else _gains(overall) + ': ' + _cost(overall)} | {diff} | "
                    f"{s['candidates_run']}, {s['candidates_certified']} / {s['candidates_total']} |")
    lines += rows + [""]
    b = answer["pac"]["bounds"][0]
    lines.append(f"The certified bound of sup ||X||/||z|| over the region is {b['upper']:.4g} (sampled >= {b['lower']:.4g}), "
                 "the same for both laws (X does not depend on the law); the thesis's rho = 0.35 is far below it."
                 if b.get("upper") is not None else "The bound of sup ||X||/||z|| is not certified for this arm.")
    notes = sorted({n for law in LAWS for n in answer[law]["notes"] if not n.startswith(("every grid", "the runs start"))})
    starts = next((n for n in answer["pac"]["notes"] if n.startswith("the runs start")), None)
    if starts:
        lines.append(f"- As in Table 4.1's own runs, {starts}.")
    for n in notes:
        lines.append(f"- {n}")
    sac = answer["sac"]
    if not sac["certifiable"]:
        lines += ["", f"SAC: not certifiable. {sac['why']}; here `effectiveness` {sac['premise']['status']} "
                      f"({sac['premise']['detail']})."]
    lines.append("")
    return lines


def certified_column(value: list[float] | None, i: int) -> float:
    """Row ``i`` of a certified column (NaN where there is none)."""
    return math.nan if value is None else float(value[i])
