"""The chapter 4 study: Table 4.1 beside the thesis, figures, sensitivity (one section of the report
that ``adaptarm reproduce`` writes, :mod:`.reproduce`).

Runs are kept in the run store (:mod:`.store`): an interrupted study continues where it stopped.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.progress import Progress

from ..analysis.perfect_tracking import (
    TorqueIntegrals,
    perfect_tracking_cumulative,
    time_to_reach,
)
from ..errors import SimulationDiverged
from ..scenarios import get_scenario
from ..simulation.result import SimulationResult
from .artifacts import ArtifactCache
from .ch4_certified import certified_column, certified_gains, table_values
from .ch4_certified import markdown as certified_markdown
from .common import ROWS, derived_key, perfect_tracking_for, perfect_tracking_rows, run_figure
from .render import table_md
from .store import RunOutcome, run_or_load

# Table 4.1 of the thesis (75 % deficiency): rows e1, e2, tau1, tau2 for SAC, BAC, PAC.
THESIS_TABLE_4_1: dict[str, list[float]] = {
    "sac": [0.7807, 0.2342, 24.3091, 4.5343],
    "bac": [0.4767, 0.1292, 17.997, 4.1474],
    "pac": [0.2136, 0.0536, 14.2198, 3.9878],
}
CONTROLLERS = ("sac", "bac", "pac")


TABLE_4_1_ROWS = (
    "int e1^2 dt [rad^2 s]", "int e2^2 dt [rad^2 s]",
    "int tau1^2 dt [N^2 m^2 s] (ours: commanded; thesis: the value printed under this heading)",
    "int tau2^2 dt [N^2 m^2 s] (ours: commanded; thesis: the value printed under this heading)",
)


def _table_4_1(results: dict[str, SimulationResult], perfect: TorqueIntegrals,
               certified: dict[str, list[float] | None] | None = None) -> pd.DataFrame:
    """Table 4.1: ours beside the thesis's per law, and with ``certified`` (law -> the four figures under
    its best certified gains, None: not certifiable) a "certified gains" column per law (issue 20)."""
    rows = []
    kinds = ("ours", "thesis") + (("certified gains",) if certified is not None else ())
    for i, name in enumerate(TABLE_4_1_ROWS):
        row: dict[str, Any] = {"metric": name}
        for c in CONTROLLERS:
            m = results[c].metrics
            row[f"{c.upper()} ours"] = (m.ise + m.ist)[i]
            row[f"{c.upper()} thesis"] = THESIS_TABLE_4_1[c][i]
            if certified is not None:
                value = certified.get(c)
                row[f"{c.upper()} certified gains"] = "not certifiable" if value is None and c == "sac" else \
                    certified_column(value, i)
        rows.append(row)
    columns = [f"{c.upper()} {w}" for c in CONTROLLERS for w in kinds]
    rows += perfect_tracking_rows(perfect, columns, ("joint 1", "joint 2"))
    return pd.DataFrame(rows)


def _running_facts(overrides: dict[str, Any], t_run: float, t_ends: list[float], cache: ArtifactCache | None) -> dict[str, Any]:
    """What the report reads from the running perfect-tracking integrals (commanded) of the default
    settings over ``t_run``: when each reaches each printed torque value (``reach``, per controller and
    joint, nan: never) and their values at each of ``t_ends`` (``at``); kept in ``cache``."""
    scenario = get_scenario("thesis-ch4")
    settings = scenario.settings(dict(overrides))

    def compute() -> dict[str, Any]:
        setup = scenario.build(settings, "pac")
        t, _, commanded = perfect_tracking_cumulative(setup.model, setup.trajectory, setup.effectiveness, t_run)
        reach = {f"{c}{j}": time_to_reach(t, commanded[:, j], THESIS_TABLE_4_1[c][2 + j]) for c in CONTROLLERS for j in range(2)}
        at = {f"{t_end:g}": [float(np.interp(t_end, t, commanded[:, j])) for j in range(2)] for t_end in t_ends}
        return {"reach": reach, "at": at}

    if cache is None:
        return compute()
    key = derived_key("thesis-ch4", settings, "perfect-tracking-running", t_run=t_run, t_ends=t_ends)
    return cache.numbers(f"perfect-running-thesis-ch4-{t_run:g}s", key, compute)


def _torque_rows_check(
    results: dict[str, SimulationResult], perfect: TorqueIntegrals, reach: dict[str, float | None]
) -> pd.DataFrame:
    """The thesis's printed torque values against the commanded perfect-tracking integral (``reach``:
    when the running integral reaches each, :func:`_running_facts`)."""
    rows = []
    for c in CONTROLLERS:
        for j in range(2):
            printed = THESIS_TABLE_4_1[c][2 + j]
            rows.append({
                "controller": c.upper(), "joint": j + 1, "thesis, printed": printed,
                "perfect tracking, commanded": float(perfect.commanded[j]),
                "factor (perfect tracking / printed)": float(perfect.commanded[j]) / printed,
                "perfect tracking reaches the printed value by [s]": _number(reach[f"{c}{j}"]),
                "ours commanded / perfect tracking": results[c].metrics.ist[j] / float(perfect.commanded[j]),
            })
    return pd.DataFrame(rows)


def _number(value: float | None) -> float:
    """A cached number (JSON keeps a NaN as null) as a float."""
    return float("nan") if value is None else float(value)


def _metrics_row(label: str, outcome: RunOutcome) -> dict[str, Any]:
    row: dict[str, Any] = {"variant": label, "controller": outcome.controller.upper()}
    if outcome.result is None:
        row.update({k: np.nan for k in ROWS})
        row["final delta_hat"] = "diverged"
        row["bound enforcements"] = ""
        return row
    m = outcome.result.metrics
    for k, v in zip(ROWS, m.ise + m.ist, strict=True):
        row[k] = v
    row["final delta_hat"] = ", ".join(f"{v:.4f}" for v in outcome.result.delta_hat[-1])
    row["bound enforcements"] = ", ".join(str(v) for v in outcome.result.bound_enforcements)
    return row


SENSITIVITY: tuple[tuple[str, dict[str, Any], tuple[str, ...]], ...] = (
    ("phi_hat0 = zero", {"phi_hat0": "zero"}, CONTROLLERS),
    ("delta_hat0 = -0.52", {"delta_hat0": -0.52}, ("bac", "pac")),
    ("delta_hat0 = -0.76", {"delta_hat0": -0.76}, ("bac", "pac")),
    ("epsilon = 0.001", {"epsilon": 0.001}, ("pac",)),
    ("epsilon = 0.05", {"epsilon": 0.05}, ("pac",)),
    ("p2 = 0.196 (literature)", {"p2": 0.196}, CONTROLLERS),
    ("continuous mode", {"mode": "continuous", "engine": "auto"}, CONTROLLERS),
    ("update_sign = as_printed", {"update_sign": "as_printed"}, ("bac", "pac")),
    ("as_printed, continuous", {"update_sign": "as_printed", "mode": "continuous", "engine": "auto"},
     ("bac", "pac")),
)


def _slug(label: str) -> str:
    """Folder name of a sensitivity variant."""
    return label.replace(" ", "").replace("=", "-").replace(",", "-").replace("(", "").replace(")", "")


TRACE_EVERY = 10  # traces at 100 Hz: the figures need no more, the metrics are exact at any decimation


def chapter4_report(
    root: Path, *, resume: bool = True, sensitivity: bool = True, console: Console | None = None,
    overrides: dict[str, Any] | None = None, cache: ArtifactCache | None = None, certified: bool = True,
) -> tuple[dict[str, RunOutcome], str]:
    """Run (or load) the chapter 4 study under ``root/ch4`` and return its outcomes and its Markdown
    section (figures written under ``root/ch4/figures``, each with its interactive twin; figures and
    derived numbers made before from the same inputs are reused from ``cache``, default: the artifact
    cache of ``root``, :mod:`.artifacts`).

    With ``certified`` (default), Table 4.1 gets a "certified gains" column per law: the runs under the
    best certified gains of a coarse gain search, cached like the figures (:mod:`.ch4_certified`).

    Raises :class:`~adaptarm.errors.SimulationDiverged` if a default run diverged (there is no Table
    4.1 without it)."""
    ch4_overrides = {"record_every": TRACE_EVERY, **(overrides or {})}
    console = console or Console()
    ch4 = Path(root) / "ch4"
    cache = cache if cache is not None else ArtifactCache(Path(root))
    started = time.perf_counter()
    jobs: list[tuple[str, str, dict[str, Any]]] = [(f"default-{c}", c, dict(ch4_overrides)) for c in CONTROLLERS]
    if sensitivity:
        for label, variant, ctrls in SENSITIVITY:
            jobs += [(f"{_slug(label)}-{c}", c, {**ch4_overrides, **variant}) for c in ctrls]
    outcomes: dict[str, RunOutcome] = {}
    with Progress(console=console, transient=False) as progress:
        task = progress.add_task("chapter 4 runs", total=len(jobs))
        for label, ctrl, job_overrides in jobs:
            progress.update(task, description=f"run {label}")
            outcomes[label] = run_or_load(ch4, label, "thesis-ch4", ctrl, job_overrides, resume)
            progress.advance(task)
    defaults = {c: outcomes[f"default-{c}"].result for c in CONTROLLERS}
    for c, res in defaults.items():
        if res is None:
            raise SimulationDiverged(0.0, f"default chapter 4 {c.upper()} run ({outcomes[f'default-{c}'].diverged})",
                                     float("nan"), float("nan"))
    results: dict[str, SimulationResult] = {c: r for c, r in defaults.items() if r is not None}

    from .interactive import result_panels

    figures: list[tuple[str, str]] = []
    numbers = {"sac": ("4.1", "4.2"), "bac": ("4.3", "4.4"), "pac": ("4.5", "4.6")}
    for c in CONTROLLERS:
        res = results[c]
        for kind, fig_no in (("tracking", numbers[c][0]), ("torque", numbers[c][1]), ("estimates", numbers[c][1])):
            caption = f"Figure {fig_no} ({kind}), {c.upper()}"
            png, _ = run_figure(cache, f"ch4/figures/{c}_{kind}.png", outcomes[f"default-{c}"], caption,
                                lambda res=res, kind=kind: res.plot(kind), lambda res=res, kind=kind: result_panels(res, kind),
                                code=("adaptarm.simulation.result",))
            figures.append((caption, png))
    answer = None
    if certified:
        answer = certified_gains(Path(root), ch4_overrides, cache)
    md = _markdown(results, outcomes, figures, sensitivity, time.perf_counter() - started, ch4_overrides, cache=cache,
                   certified=answer)
    return outcomes, md


def _markdown(
    results: dict[str, SimulationResult], outcomes: dict[str, RunOutcome], figures: list[tuple[str, str]],
    sensitivity: bool, wall: float, overrides: dict[str, Any] | None = None, cache: ArtifactCache | None = None,
    certified: dict[str, Any] | None = None,
) -> str:
    settings = results["pac"].meta["settings"]
    t_run = results["pac"].metrics.duration
    scenario = get_scenario("thesis-ch4")
    setup = scenario.build(scenario.settings(dict(overrides or {})), "pac")
    perfect = perfect_tracking_for("thesis-ch4", dict(overrides or {}), "pac", t_run, cache)
    t_ends = [t for t in (10.0, 20.0, 30.0) if t < t_run] + [t_run]
    facts = _running_facts(dict(overrides or {}), t_run, t_ends, cache)
    check = _torque_rows_check(results, perfect, facts["reach"])
    factor = check["factor (perfect tracking / printed)"]
    reach = check["perfect tracking reaches the printed value by [s]"]
    ours_ratio = check["ours commanded / perfect tracking"]
    rms = {c: [float(np.sqrt(v / results[c].metrics.duration)) for v in results[c].metrics.ist] for c in CONTROLLERS}
    effectiveness = ", ".join(f"{100 * (1.0 + d):.0f} %" for d in np.unique(setup.effectiveness.delta(0.0)))
    lines = [
        "# adaptarm: thesis chapter 4 reproduced",
        "",
        "Two-link arm (IMI model), 75 % actuator deficiency (delta = -0.75), trajectory (4.1), "
        f"{settings['t_final']:g} s, {settings['mode']} mode at {settings['rate_hz']:g} Hz. "
        "Settings the thesis omits are our choices (see README, *Chosen defaults*).",
        "",
        "## Table 4.1 beside the thesis",
        "",
        table_md(_table_4_1(results, perfect, None if certified is None else table_values(certified))),
        "",
        r"Ours: error integrals $\int_0^T e_i^2 \, dt$ of $e = q_d - q$ and torque integrals $\int_0^T \tau_i^2 \, dt$ "
        f"of the *commanded* torque over the run (T = {t_run:g} s). Thesis: the values printed in Table 4.1 under "
        r"$\int \lVert \tau_i \rVert^2 \, dt$. The last four rows are the torque that perfect tracking needs, the "
        "inverse dynamics of the desired trajectory of the true plant (README, *Metrics*): applied",
        "",
        r"$$\tau^*(t) = M(q_d) \, \ddot q_d + C(q_d, \dot q_d) \, \dot q_d + G(q_d) + F(\dot q_d),$$",
        "",
        r"commanded $\tau^* / (1 + \delta)$.",
        "",
        *(certified_markdown(certified) if certified is not None else []),
        "### The thesis's torque rows against perfect tracking",
        "",
        table_md(check),
        "",
        f"Following the trajectory exactly over {t_run:g} s takes int tau1^2 dt = {perfect.applied[0]:.4g} and "
        f"int tau2^2 dt = {perfect.applied[1]:.4g} N^2 m^2 s of delivered torque, i.e. {perfect.commanded[0]:.4g} and "
        f"{perfect.commanded[1]:.4g} commanded at {effectiveness} effectiveness. Our runs command "
        f"{ours_ratio.min():.2f} to {ours_ratio.max():.2f} times that (perfect tracking is not a strict lower "
        "bound: a run that lags the trajectory can use less). The values the thesis prints under "
        f"int tau^2 dt are {factor.min():.0f} to {factor.max():.0f} times smaller than the commanded perfect-tracking "
        f"integrals, and perfect tracking reaches each of them within the first {np.nanmax(reach):.2g} s. Whatever the "
        "thesis's final time, they cannot be torque-squared integrals of this run at the errors it reports; what "
        "they are is not recoverable from the thesis. Nor are they RMS torques: our RMS commanded torques are "
        f"{rms['sac'][0]:.4g} (SAC), {rms['bac'][0]:.4g} (BAC) and {rms['pac'][0]:.4g} (PAC) N m on joint 1 against "
        f"printed values of {THESIS_TABLE_4_1['sac'][2]:.4g}, {THESIS_TABLE_4_1['bac'][2]:.4g} and "
        f"{THESIS_TABLE_4_1['pac'][2]:.4g}.",
        "",
        "## Other metrics (our runs)",
        "",
    ]
    rows = []
    for c in CONTROLLERS:
        m = results[c].metrics
        rows.append({
            "controller": c.upper(), "RMS e1 [deg]": m.rms_error_deg[0], "RMS e2 [deg]": m.rms_error_deg[1],
            "max e1 [deg]": m.max_error_deg[0], "max e2 [deg]": m.max_error_deg[1],
            "average error [deg]": m.average_error_deg,
            "final delta_hat": ", ".join(f"{v:.4f}" for v in results[c].delta_hat[-1]),
            "bound enforcements": ", ".join(str(v) for v in results[c].bound_enforcements),
            "wall time [s]": results[c].meta.get("wall_time_s", float("nan")),
        })
    lines += [table_md(pd.DataFrame(rows)), ""]
    # t_final sensitivity from truncations of the default runs (exact: runs are causal)
    trunc_rows = []
    for t_end in t_ends:
        at_end = [_number(v) for v in facts["at"][f"{t_end:g}"]]
        for c in CONTROLLERS:
            r = results[c].truncate(t_end)
            trunc_rows.append({"t_final [s]": t_end, "controller": c.upper(),
                               **dict(zip(ROWS, r.metrics.ise + r.metrics.ist, strict=True)),
                               "perfect tracking int tau1^2 dt, commanded": at_end[0],
                               "perfect tracking int tau2^2 dt, commanded": at_end[1]})
    lines += ["## Sensitivity to the final time", "", table_md(pd.DataFrame(trunc_rows)), ""]
    if sensitivity:
        sens_rows = [_metrics_row("default", outcomes[f"default-{c}"]) for c in CONTROLLERS]
        for variant, _, ctrls in SENSITIVITY:
            for c in ctrls:
                outcome = outcomes.get(f"{_slug(variant)}-{c}")
                if outcome is not None:
                    sens_rows.append(_metrics_row(variant, outcome))
        lines += [
            "## Sensitivity to the settings the thesis omits, and to the update-law sign",
            "",
            table_md(pd.DataFrame(sens_rows)),
            "",
        ]
        diverged = [(k, o.diverged) for k, o in outcomes.items() if o.diverged]
        for label, message in diverged:
            lines.append(f"- `{label}`: {message}")
        lines.append("")
    lines += ["## Figures", ""]
    for caption, path in figures:
        lines += [f"### {caption}", "", f"![{caption}]({path})", ""]
    lines += [f"_Study wall time {wall:.1f} s (runs loaded from a previous call count as zero)._", ""]
    return "\n".join(lines)
