"""``adaptarm reproduce``: the chapter 4 study, Table 4.1 beside the thesis, figures, sensitivity.

Every run is saved as ``runs/<label>/trace.parquet`` + ``summary.json`` as soon as it finishes; a
rerun with the same settings loads it instead of recomputing (``resume=True``), so an interrupted
study continues where it stopped.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.progress import Progress

from ..errors import ParameterError, SimulationDiverged
from ..scenarios import get_scenario, settings_hash
from ..simulation.result import SimulationResult
from .render import save_figure, table_md, write_report

# Table 4.1 of the thesis (75 % deficiency): rows e1, e2, tau1, tau2 for SAC, BAC, PAC.
THESIS_TABLE_4_1: dict[str, list[float]] = {
    "sac": [0.7807, 0.2342, 24.3091, 4.5343],
    "bac": [0.4767, 0.1292, 17.997, 4.1474],
    "pac": [0.2136, 0.0536, 14.2198, 3.9878],
}
CONTROLLERS = ("sac", "bac", "pac")
ROWS = ("int e1^2 dt", "int e2^2 dt", "int tau1^2 dt", "int tau2^2 dt")


@dataclass
class RunOutcome:
    label: str
    controller: str
    overrides: dict[str, Any]
    result: SimulationResult | None
    diverged: str | None = None
    loaded: bool = False


def run_or_load(
    root: Path, label: str, scenario_name: str, controller: str, overrides: dict[str, Any], resume: bool
) -> RunOutcome:
    """Run one scenario (saving it under ``root/runs/label``), or load it if already there with the same settings."""
    scenario = get_scenario(scenario_name)
    settings = scenario.settings(overrides)
    folder = root / "runs" / label
    digest = settings_hash(settings)
    summary_path = folder / "summary.json"
    if resume and summary_path.exists():
        stored = json.loads(summary_path.read_text())
        if stored.get("settings_hash") == digest and stored.get("controller") == controller:
            if stored.get("diverged"):
                return RunOutcome(label, controller, overrides, None, stored["message"], loaded=True)
            return RunOutcome(label, controller, overrides, SimulationResult.load(folder), loaded=True)
    try:
        result = scenario.run(settings, controller)
    except SimulationDiverged as exc:
        from .._io import atomic_write_text

        record = {"scenario": scenario.name, "controller": controller, "settings_hash": digest,
                  "settings": settings.model_dump(mode="json"), "diverged": True, "message": str(exc)}
        atomic_write_text(summary_path, json.dumps(record, indent=2) + "\n")
        return RunOutcome(label, controller, overrides, None, str(exc))
    result.save(folder)
    return RunOutcome(label, controller, overrides, result)


def _table_4_1(results: dict[str, SimulationResult]) -> pd.DataFrame:
    rows = []
    for i, name in enumerate(ROWS):
        row: dict[str, Any] = {"metric": name}
        for c in CONTROLLERS:
            m = results[c].metrics
            ours = (m.ise + m.ist)[i]
            row[f"{c.upper()} ours"] = ours
            row[f"{c.upper()} thesis"] = THESIS_TABLE_4_1[c][i]
        rows.append(row)
    for j in range(2):  # the thesis's torque rows match the RMS torque in magnitude, not the integral
        row = {"metric": f"RMS tau{j + 1} [N m]"}
        for c in CONTROLLERS:
            r = results[c]
            row[f"{c.upper()} ours"] = float(np.sqrt(r.metrics.ist[j] / r.metrics.duration))
            row[f"{c.upper()} thesis"] = THESIS_TABLE_4_1[c][2 + j]
        rows.append(row)
    return pd.DataFrame(rows)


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
    ("continuous mode", {"mode": "continuous"}, CONTROLLERS),
    ("update_sign = as_printed", {"update_sign": "as_printed"}, ("bac", "pac")),
    ("as_printed, continuous", {"update_sign": "as_printed", "mode": "continuous"}, ("bac", "pac")),
)


def _slug(label: str) -> str:
    """Folder name of a sensitivity variant."""
    return label.replace(" ", "").replace("=", "-").replace(",", "-").replace("(", "").replace(")", "")


def reproduce_thesis(
    out: Path, *, resume: bool = True, sensitivity: bool = True, console: Console | None = None,
    chapter5: bool = True, overrides: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Run the chapter 4 study (and the chapter 5 campaign) and write ``report.md``, ``report.html``
    and figures under ``out``.

    ``overrides`` apply to every run of the chapter(s) whose settings have that key (``t_final``,
    say); a key neither chapter knows is an error.
    """
    from ..scenarios import QArmSettings, ThesisCh4Settings

    overrides = dict(overrides or {})
    for key in overrides:
        if key not in ThesisCh4Settings.model_fields and key not in QArmSettings.model_fields:
            raise ParameterError(key, "unknown setting for reproduce: not a thesis-ch4 or qarm-<case> setting")
    ch4_overrides = {k: v for k, v in overrides.items() if k in ThesisCh4Settings.model_fields}
    ch5_overrides = {k: v for k, v in overrides.items() if k in QArmSettings.model_fields and k != "case"}
    console = console or Console()
    root = Path(out)
    ch4 = root / "ch4"
    fig_dir = ch4 / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    jobs: list[tuple[str, str, dict[str, Any]]] = [(f"default-{c}", c, dict(ch4_overrides)) for c in CONTROLLERS]
    if sensitivity:
        for label, variant, ctrls in SENSITIVITY:
            jobs += [(f"{_slug(label)}-{c}", c, {**ch4_overrides, **variant}) for c in ctrls]
    outcomes: dict[str, RunOutcome] = {}
    with Progress(console=console, transient=False) as progress:
        task = progress.add_task("chapter 4 runs", total=len(jobs))
        for label, ctrl, overrides in jobs:
            progress.update(task, description=f"run {label}")
            outcomes[label] = run_or_load(ch4, label, "thesis-ch4", ctrl, overrides, resume)
            progress.advance(task)
    defaults = {c: outcomes[f"default-{c}"].result for c in CONTROLLERS}
    for c, res in defaults.items():
        if res is None:
            raise SimulationDiverged(0.0, f"default chapter 4 {c.upper()} run ({outcomes[f'default-{c}'].diverged})", float("nan"), float("nan"))
    results: dict[str, SimulationResult] = {c: r for c, r in defaults.items() if r is not None}

    figures: list[tuple[str, str]] = []
    numbers = {"sac": ("4.1", "4.2"), "bac": ("4.3", "4.4"), "pac": ("4.5", "4.6")}
    for c in CONTROLLERS:
        for kind, fig_no in (("tracking", numbers[c][0]), ("torque", numbers[c][1]), ("estimates", numbers[c][1])):
            path = fig_dir / f"{c}_{kind}.png"
            save_figure(results[c].plot(kind), path)
            figures.append((f"Figure {fig_no} ({kind}), {c.upper()}", path.relative_to(root).as_posix()))

    md = _markdown(results, outcomes, figures, sensitivity, time.perf_counter() - started)
    if chapter5:
        from .ch5 import campaign_report

        _, _, md5 = campaign_report(root, resume=resume, sensitivity=sensitivity, console=console, overrides=ch5_overrides)
        md = md + "\n" + md5.replace("# adaptarm: thesis chapter 5", "# Thesis chapter 5", 1)
    paths = {"markdown": root / "report.md", "html": root / "report.html"}
    write_report(md, paths["markdown"], paths["html"], "adaptarm: thesis chapters 4 and 5 reproduced")
    return paths


def _markdown(
    results: dict[str, SimulationResult], outcomes: dict[str, RunOutcome], figures: list[tuple[str, str]],
    sensitivity: bool, wall: float,
) -> str:
    settings = results["pac"].meta["settings"]
    lines = [
        "# adaptarm: thesis chapter 4 reproduced",
        "",
        "Two-link arm (IMI model), 75 % actuator deficiency (delta = -0.75), trajectory (4.1), "
        f"{settings['t_final']:g} s, {settings['mode']} mode at {settings['rate_hz']:g} Hz. "
        "Settings the thesis omits are our choices (see README, *Chosen defaults*).",
        "",
        "## Table 4.1 beside the thesis",
        "",
        table_md(_table_4_1(results)),
        "",
        "Our torque integrals are about two orders of magnitude above the thesis's torque rows, whose "
        "magnitudes are instead close to our RMS torques (last two rows): we read the thesis's torque "
        "rows as RMS values or integrals over a different normalisation, and report both.",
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
    t_run = float(settings["t_final"])
    for t_end in [t for t in (10.0, 20.0, 30.0) if t < t_run] + [t_run]:
        for c in CONTROLLERS:
            r = results[c].truncate(t_end)
            trunc_rows.append({"t_final [s]": t_end, "controller": c.upper(),
                               **dict(zip(ROWS, r.metrics.ise + r.metrics.ist, strict=True))})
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
