"""``adaptarm campaign thesis-ch5``: the chapter 5 cases on the simulated QArm, Tables 5.1-5.5 beside
the thesis, the abstract's average errors, time spent saturated, figures, and sensitivity.

Runs are saved under ``<out>/ch5/runs/<label>/`` as they finish and reused on a rerun with the same
settings (resume).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.progress import Progress

from ..analysis.metrics import mean_summed_ise
from ..analysis.perfect_tracking import TorqueIntegrals
from ..errors import ParameterError
from ..scenarios import CASES, FIDELITY_LEVELS
from ..scenarios.qarm_ch5 import FIDELITY_DOC
from ..simulation.result import SimulationResult
from .artifacts import ArtifactCache
from .common import ROWS, perfect_tracking_for, perfect_tracking_rows, plotly_asset, run_figure
from .render import table_md, with_contents, write_report
from .store import RunOutcome, run_or_load

CONTROLLERS = ("sac", "bac", "pac")
CASE_TITLES = {
    "overdrive40": ("5.1", "40 % overdrive"), "deficiency20": ("5.2", "20 % deficiency"),
    "deficiency40": ("5.3", "40 % deficiency"), "deficiency60": ("5.4", "60 % deficiency"),
    "deficiency80": ("5.5", "80 % deficiency"),
}
# Tables 5.1-5.5: rows e1, e2, tau1, tau2 (shoulder, elbow) for SAC, BAC, PAC.
THESIS_TABLES: dict[str, dict[str, list[float]]] = {
    "overdrive40": {"sac": [0.2398, 0.6679, 1.755e5, 5.847e5], "bac": [0.1800, 1.1833, 7.237e4, 4.357e5],
                    "pac": [0.2921, 0.9496, 1.311e5, 2.278e5]},
    "deficiency20": {"sac": [0.3160, 1.2379, 5.794e4, 1.736e5], "bac": [0.2602, 1.4588, 8.567e4, 2.816e5],
                     "pac": [0.4554, 0.5494, 5.257e6, 1.997e7]},
    "deficiency40": {"sac": [0.6854, 2.0288, 4.719e4, 8.757e4], "bac": [0.1944, 1.3446, 7.005e4, 1.607e5],
                     "pac": [0.4127, 0.6510, 2.938e6, 1.222e7]},
    "deficiency60": {"sac": [2.0778, 4.4453, 3.817e4, 5.094e4], "bac": [0.2179, 1.6447, 5.673e4, 1.271e5],
                     "pac": [0.3513, 0.5764, 1.181e6, 4.889e6]},
    "deficiency80": {"sac": [11.2912, 15.7847, 3.102e4, 2.773e4], "bac": [0.9543, 6.6455, 3.633e4, 4.383e4],
                     "pac": [0.2374, 0.5831, 2.623e5, 1.195e6]},
}
# The abstract's "average error" per controller, printed as degrees; it is the mean over the five cases
# of int e1^2 dt + int e2^2 dt from Tables 5.1-5.5 (rad^2 s), see mean_summed_ise.
THESIS_ABSTRACT_AVERAGE_ERROR = {"bac": 2.816, "pac": 1.012}

SENSITIVITY_CASE = "deficiency60"
SENSITIVITY: tuple[tuple[str, dict[str, Any]], ...] = (
    ("initial pose q0 = [5, -5] deg", {"q0_deg": [5.0, -5.0]}),
    ("phi_hat0 = zero", {"phi_hat0": "zero"}),
    ("rho = 0", {"rho": 0.0}),
    ("rho = 3", {"rho": 3.0}),
    ("torque-to-PWM scale [1.5, 0.5] (Quanser model)", {"pwm_scale": [1.5, 0.5]}),
    ("regressor as printed (3.7)-(3.11)", {"regressor": "as_printed"}),
    ("update_sign = as_printed", {"update_sign": "as_printed"}),
    ("fidelity ideal", {"fidelity": "ideal"}),
    ("fidelity ideal, continuous mode, first 20 s", {"fidelity": "ideal", "mode": "continuous", "engine": "auto", "t_final": 20.0}),
    ("fidelity friction", {"fidelity": "friction"}),
    ("fidelity sensing", {"fidelity": "sensing"}),
    ("fidelity limits", {"fidelity": "limits"}),
)


def _slug(text: str) -> str:
    keep = "".join(ch if ch.isalnum() else "-" for ch in text.lower())
    return "-".join(part for part in keep.split("-") if part)


TRACE_EVERY = 10  # traces at 50 Hz (the trajectory's period is 6.3 s); the metrics are exact at any decimation


def run_campaign(
    out: Path, *, fidelity: str = "motor", overrides: dict[str, Any] | None = None, resume: bool = True,
    sensitivity: bool = True, console: Console | None = None,
) -> dict[str, RunOutcome]:
    """All case x controller runs (and, optionally, the sensitivity runs); returns them by label."""
    if fidelity not in FIDELITY_LEVELS:
        raise ParameterError("fidelity", f"must be one of {', '.join(FIDELITY_LEVELS)}, got {fidelity!r}")
    console = console or Console()
    base = {"fidelity": fidelity, "record_every": TRACE_EVERY, **(overrides or {})}
    jobs = [(f"{case}-{c}", f"qarm-{case}", c, base) for case in CASES for c in CONTROLLERS]
    if sensitivity:
        for label, ov in SENSITIVITY:
            merged = {**base, **ov}
            jobs += [(f"sens-{_slug(label)}-{c}", f"qarm-{SENSITIVITY_CASE}", c, merged) for c in ("bac", "pac")]
    outcomes: dict[str, RunOutcome] = {}
    with Progress(console=console) as progress:
        task = progress.add_task("chapter 5 runs", total=len(jobs))
        for label, scenario, ctrl, ov in jobs:
            progress.update(task, description=f"run {label}")
            outcomes[label] = run_or_load(Path(out) / "ch5", label, scenario, ctrl, ov, resume)
            progress.advance(task)
    return outcomes


def campaign_summary(outcomes: dict[str, RunOutcome], fidelity: str, cache: ArtifactCache | None = None) -> dict[str, Any]:
    """The ``--json`` object: one entry per case and controller, and the abstract's error metric.

    ``abstract_error_rad2s`` holds the like-for-like abstract figure, the mean over the five cases of
    ``int e1^2 dt + int e2^2 dt`` [rad^2 s]: ``ours``, ``thesis_tables`` (computed from Tables 5.1-5.5)
    and ``thesis_abstract`` (as printed, 2.816 and 1.012).  ``average_error_deg`` is our own figure, the
    mean over the cases of the time-averaged error norm (1/T) int ||e|| dt [deg]; the thesis has none.
    Each case entry carries the perfect-tracking torque integrals of its plant (``perfect_tracking``),
    read from ``cache`` where an earlier report computed them.
    """
    cases = []
    for case in CASES:
        perfect = _perfect(case, outcomes, cache)
        for c in CONTROLLERS:
            o = outcomes[f"{case}-{c}"]
            entry: dict[str, Any] = {"case": case, "controller": c}
            if o.result is None:
                entry.update(diverged=True, message=o.diverged)
            else:
                entry.update(metrics=o.result.metrics.to_dict(), saturation_fraction=o.result.stage_fraction("saturation"),
                             rate_limit_fraction=o.result.stage_fraction("rate_limit"),
                             final={"delta_hat": o.result.delta_hat[-1].tolist(), "phi_hat": o.result.phi_hat[-1].tolist()})
            entry["perfect_tracking"] = {"t_final": perfect.t_final, "applied": perfect.applied.tolist(),
                                         "commanded": perfect.commanded.tolist()}
            cases.append(entry)
    return {"campaign": "thesis-ch5", "fidelity": fidelity, "cases": cases,
            "abstract_error_rad2s": {
                "definition": "mean over the five cases of int e1^2 dt + int e2^2 dt [rad^2 s]",
                "ours": _abstract_errors(outcomes), "thesis_tables": thesis_abstract_errors(),
                "thesis_abstract": dict(THESIS_ABSTRACT_AVERAGE_ERROR),
            },
            "average_error_deg": _average_errors(outcomes)}


def thesis_abstract_errors() -> dict[str, float]:
    """The abstract's error metric computed from Tables 5.1-5.5: mean over the cases of the summed
    error integrals [rad^2 s], per controller."""
    return {c: mean_summed_ise([THESIS_TABLES[case][c][:2] for case in CASES]) for c in CONTROLLERS}


def _abstract_errors(outcomes: dict[str, RunOutcome]) -> dict[str, float]:
    """Ours: mean over the cases of int e1^2 dt + int e2^2 dt [rad^2 s] (nan if a run diverged)."""
    out = {}
    for c in CONTROLLERS:
        runs = [outcomes[f"{case}-{c}"].result for case in CASES]
        out[c] = mean_summed_ise([r.metrics.ise for r in runs if r is not None]) if all(runs) else float("nan")
    return out


def _average_errors(outcomes: dict[str, RunOutcome]) -> dict[str, float]:
    """Ours: mean over the cases of (1/T) int ||e|| dt [deg] (nan if a run diverged)."""
    out = {}
    for c in CONTROLLERS:
        values = [outcomes[f"{case}-{c}"].result.metrics.average_error_deg for case in CASES
                  if outcomes[f"{case}-{c}"].result is not None]
        out[c] = float(np.mean(values)) if len(values) == len(CASES) else float("nan")
    return out


def _run_length(outcomes: dict[str, RunOutcome]) -> str:
    """Controller rate, mode and length of the campaign's runs, as text (``"500 Hz sampled-data control,
    100 s per run"``)."""
    done = [o.result for k, o in outcomes.items() if o.result is not None and not k.startswith("sens-")]
    if not done:
        return "no completed run"
    rates = sorted({float(r.meta["settings"]["rate_hz"]) for r in done})
    modes = sorted({"sampled-data" if r.mode == "sampled" else "continuous-time" for r in done})
    lengths = sorted({round(r.metrics.duration, 6) for r in done})
    return (" / ".join(f"{v:g} Hz" for v in rates) + " " + " / ".join(modes) + " control, "
            + " / ".join(f"{v:g} s" for v in lengths) + " per run")


def _perfect(case: str, outcomes: dict[str, RunOutcome], cache: ArtifactCache | None = None) -> TorqueIntegrals:
    """Perfect-tracking integrals of a case's plant over its run length (shared by its controllers; kept
    in the report's artifact ``cache``)."""
    runs = [outcomes[f"{case}-{c}"] for c in CONTROLLERS]
    done = [o for o in runs if o.result is not None]
    first = done[0] if done else runs[0]
    t_final = first.result.metrics.duration if first.result is not None else None
    return perfect_tracking_for(f"qarm-{case}", first.overrides, first.controller, t_final, cache)


CASE_ROWS = ("int e1^2 dt [rad^2 s]", "int e2^2 dt [rad^2 s]", "int tau1^2 dt [N^2 m^2 s] (ours: commanded; thesis: as printed)",
             "int tau2^2 dt [N^2 m^2 s] (ours: commanded; thesis: as printed)")


def _case_table(case: str, outcomes: dict[str, RunOutcome], cache: ArtifactCache | None = None) -> pd.DataFrame:
    rows = []
    for i, name in enumerate(CASE_ROWS):
        row: dict[str, Any] = {"metric": name}
        for c in CONTROLLERS:
            res = outcomes[f"{case}-{c}"].result
            row[f"{c.upper()} ours"] = np.nan if res is None else (res.metrics.ise + res.metrics.ist)[i]
            row[f"{c.upper()} thesis"] = THESIS_TABLES[case][c][i]
        rows.append(row)
    columns = [f"{c.upper()} {w}" for c in CONTROLLERS for w in ("ours", "thesis")]
    rows += perfect_tracking_rows(_perfect(case, outcomes, cache), columns, ("shoulder", "elbow"))
    for stage in ("saturation", "rate_limit"):
        for j, joint in enumerate(("shoulder", "elbow")):
            row = {"metric": f"time {'saturated' if stage == 'saturation' else 'rate-limited'}, {joint} [%]"}
            for c in CONTROLLERS:
                res = outcomes[f"{case}-{c}"].result
                row[f"{c.upper()} ours"] = np.nan if res is None else 100 * res.stage_fraction(stage)[j]
                row[f"{c.upper()} thesis"] = np.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _case_mosaic(with_delta: bool, n_groups: int) -> list[list[str]]:
    """Panel layout of :func:`plot_case`: one column, every panel the figure's full width (a 100 s run
    needs it: 16 periods of the trajectory, and the error's spikes at each reversal)."""
    names = ["angle", "velocity", "error", *(["delta"] if with_delta else []), "tau0", "tau1"]
    return [[name] for name in names + [f"phi{g}" for g in range(n_groups)]]


def plot_case(res: SimulationResult, title: str):  # type: ignore[no-untyped-def]
    """The figure families of section 5.1 for one run, one figure.

    Panels, one column, each the full width with its legend above it: joint angles with the desired
    trajectories, velocities, errors, the estimated deficiency (only for controllers that estimate it:
    BAC, PAC), per joint the commanded torque, the delivered torque and the PWM duty after the limiters
    (second y-axis; PWM chain only), and the parameter estimates, one panel per unit.  Its interactive
    twin in the HTML report is :func:`.interactive.case_panels`.

    Parameters
    ----------
    res : SimulationResult
        A two-joint (shoulder, elbow) run.
    title : str
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    from ..analysis.plots import (
        estimates_delta,
        legend_off_data,
        parameter_groups,
        plot_parameter_group,
        plot_torque_panel,
    )

    with_delta = estimates_delta(res)
    groups = parameter_groups(res)
    mosaic = _case_mosaic(with_delta, len(groups))
    fig = Figure(figsize=(13, 2.3 * len(mosaic) + 0.6), layout="constrained")
    ax = fig.subplot_mosaic(mosaic, sharex=True)
    names = ("shoulder", "elbow")
    for j in range(2):
        line = ax["angle"].plot(res.t, np.degrees(res.q[:, j]), lw=0.9, label=f"{names[j]}")[0]
        ax["angle"].plot(res.t, np.degrees(res.qd[:, j]), "--", color=line.get_color(), lw=0.8,
                         label=f"{names[j]} desired")
        ax["velocity"].plot(res.t, res.dq[:, j], lw=0.7, label=names[j])
        ax["error"].plot(res.t, np.degrees(res.e[:, j]), lw=0.7, label=names[j])
        if with_delta:
            line = ax["delta"].plot(res.t, res.delta_hat[:, j], lw=0.9, label=rf"$\hat\delta$ {names[j]}")[0]
            ax["delta"].plot(res.t, res.delta[:, j], ":", color=line.get_color(), lw=0.8, label=rf"$\delta$ {names[j]} (true)")
        plot_torque_panel(ax[f"tau{j}"], res, j, names[j])
    for g, (unit, indices) in enumerate(groups):
        plot_parameter_group(ax[f"phi{g}"], res, unit, indices)
    labels = {"angle": "joint angle [deg]", "velocity": "joint velocity [rad/s]", "error": "joint error [deg]",
              "delta": r"$\hat\delta$"}
    for key, lab in labels.items():
        if key in ax:
            ax[key].set_ylabel(lab)
            ax[key].grid(alpha=0.3)
            legend_off_data(ax[key])
    bottom = mosaic[-1][0]
    ax[bottom].set_xlabel("t [s]")
    ax[bottom].set_xlim(res.t[0], res.t[-1])  # shared by every panel: no margin before t = 0
    fig.suptitle(title)
    return fig


def campaign_markdown(outcomes: dict[str, RunOutcome], out: Path, fidelity: str, wall: float, figures: bool = True,
                      cache: ArtifactCache | None = None) -> str:
    """The campaign's Markdown section; figures (PNG and interactive) are made through ``cache`` (default:
    the artifact cache of ``out``), which also records each PNG's interactive twin (``cache.twins``)."""
    root = Path(out)
    cache = cache if cache is not None else ArtifactCache(root)
    lines = [
        "# adaptarm: thesis chapter 5 replicated in simulation (QArm shoulder/elbow)",
        "",
        f"Fidelity `{fidelity}`: {FIDELITY_DOC[fidelity]} (levels are cumulative: "
        + ", ".join(f"`{lv}`" for lv in FIDELITY_LEVELS) + f"). {_run_length(outcomes)}; "
        "settings the thesis omits are listed in the README (*QArm campaign defaults*).",
        "",
        "## The abstract's average error",
        "",
    ]
    ours = _abstract_errors(outcomes)
    thesis = thesis_abstract_errors()
    lines += [table_md(pd.DataFrame([
        {"controller": c.upper(), "ours [rad^2 s]": ours[c], "thesis, from Tables 5.1-5.5 [rad^2 s]": thesis[c],
         "thesis abstract (printed as deg)": THESIS_ABSTRACT_AVERAGE_ERROR.get(c, np.nan)}
        for c in CONTROLLERS
    ]), floatfmt=".5g"), "",
        "Metric: the mean over the five cases of the summed error integrals (the first two rows of Tables 5.1-5.5),",
        "",
        r"$$\bar E = \frac{1}{5} \sum_{\text{cases}} \left( \int_0^T e_1^2 \, dt + \int_0^T e_2^2 \, dt \right).$$",
        "",
        "Computed from the thesis's tables it gives "
        + ", ".join(f"{thesis[c]:.4f} ({c.upper()})" for c in THESIS_ABSTRACT_AVERAGE_ERROR)
        + "; they differ from the abstract's "
        + ", ".join(f"{v:.3f}" for v in THESIS_ABSTRACT_AVERAGE_ERROR.values())
        + f" by at most {max(abs(thesis[c] - v) for c, v in THESIS_ABSTRACT_AVERAGE_ERROR.items()):.2g}, less than "
        "one unit of the abstract's last digit: its figures, printed as degrees, are these error integrals in rad^2 s.",
        "",
        "Our own figure (no thesis counterpart): the time-averaged error norm, mean over the five cases,",
        "",
        r"$$\frac{1}{T} \int_0^T \lVert e(t) \rVert \, dt.$$",
        "",
    ]
    avg = _average_errors(outcomes)
    lines += [table_md(pd.DataFrame([
        {"controller": c.upper(), "time-averaged error norm, ours [deg]": avg[c]} for c in CONTROLLERS
    ])), "",
        "In Tables 5.1-5.5 the perfect-tracking rows are the torque integrals of following the trajectory exactly "
        "(inverse dynamics of the simulated plant at the case's effectiveness; README, *Metrics*).",
        "",
    ]
    for case in CASES:
        number, title = CASE_TITLES[case]
        lines += [f"## Table {number}: {title}", "", table_md(_case_table(case, outcomes, cache)), ""]
        diverged = [f"- {c.upper()}: {outcomes[f'{case}-{c}'].diverged}" for c in CONTROLLERS if outcomes[f"{case}-{c}"].diverged]
        lines += diverged + ([""] if diverged else [])
    sens = [(k, o) for k, o in outcomes.items() if k.startswith("sens-")]
    if sens:
        rows = []
        for c in ("bac", "pac"):
            rows.append(_sens_row("default", outcomes[f"{SENSITIVITY_CASE}-{c}"]))
        for label, _ in SENSITIVITY:
            for c in ("bac", "pac"):
                o = outcomes.get(f"sens-{_slug(label)}-{c}")
                if o is not None:
                    rows.append(_sens_row(label, o))
        lines += [f"## Sensitivity ({CASE_TITLES[SENSITIVITY_CASE][1]}, BAC and PAC)", "", table_md(pd.DataFrame(rows)), ""]
        for k, o in sens:
            if o.diverged:
                lines.append(f"- `{k}`: {o.diverged}")
        lines.append("")
    if figures:
        from .interactive import case_panels

        lines += ["## Figures (angles, velocities, errors, torques, estimated deficiency, estimated parameters)", "",
                  "In the HTML report each figure is interactive: drag to zoom, double-click to zoom out, hover for values.",
                  ""]
        for case in CASES:
            for c in CONTROLLERS:
                outcome = outcomes[f"{case}-{c}"]
                res = outcome.result
                if res is None:
                    continue
                title = f"{CASE_TITLES[case][1]}, {c.upper()}"
                png, _ = run_figure(cache, f"ch5/figures/{case}_{c}.png", outcome, title,
                                    lambda res=res, title=title: plot_case(res, title),
                                    lambda res=res: case_panels(res), code=(__name__,))
                lines += [f"### {title}", "", f"![{case} {c}]({png})", ""]
    lines += [f"_Campaign wall time {wall:.1f} s (runs loaded from a previous call count as zero)._", ""]
    return "\n".join(lines)


def _sens_row(label: str, o: RunOutcome) -> dict[str, Any]:
    row: dict[str, Any] = {"variant": label, "controller": o.controller.upper()}
    if o.result is None:
        row.update({k: np.nan for k in ROWS})
        row["average error [deg]"] = np.nan
        row["saturated [%]"] = "diverged"
        return row
    m = o.result.metrics
    row.update(dict(zip(ROWS, m.ise + m.ist, strict=True)))
    row["average error [deg]"] = m.average_error_deg
    row["saturated [%]"] = ", ".join(f"{100 * v:.1f}" for v in o.result.stage_fraction("saturation"))
    return row


def hardware_section(out: Path, resume: bool, overrides: dict[str, Any] | None = None,
                     outcomes: dict[str, RunOutcome] | None = None) -> str:
    """"Simulation against the hardware" (:mod:`.ch5_fit`): the 15 runs at the fitted ``hardware``
    fidelity (``outcomes`` where the campaign itself ran them) beside the thesis's tables, or a line
    saying how to make the fit it needs."""
    import json

    from ..scenarios.qarm_ch5 import HARDWARE_FIT_PATH
    from .ch5_fit import hardware_markdown, run_hardware_cases

    try:
        fit = json.loads(HARDWARE_FIT_PATH.read_text())
    except OSError:
        return ("## Simulation against the hardware\n\nNot available: the fitted hardware effects "
                f"({HARDWARE_FIT_PATH.name}) are missing; `adaptarm fit-ch5 --install` makes them.\n")
    return hardware_markdown(fit, outcomes if outcomes is not None else run_hardware_cases(out, resume, overrides))


def campaign_report(
    out: Path, *, fidelity: str = "motor", resume: bool = True, sensitivity: bool = True,
    overrides: dict[str, Any] | None = None, console: Console | None = None, cache: ArtifactCache | None = None,
) -> tuple[dict[str, RunOutcome], dict[str, Path], str]:
    """Run the campaign and write ``<out>/campaign-ch5.md`` and ``.html``; returns (outcomes, paths, markdown).

    Figures and perfect-tracking integrals already made for the same inputs are reused from ``cache``
    (default: the artifact cache of ``out``, :mod:`.artifacts`); the markdown returned is the campaign's
    section without the report's header and contents.
    """
    started = time.perf_counter()
    cache = cache if cache is not None else ArtifactCache(Path(out))
    outcomes = run_campaign(out, fidelity=fidelity, overrides=overrides, resume=resume, sensitivity=sensitivity, console=console)
    md = campaign_markdown(outcomes, out, fidelity, time.perf_counter() - started, cache=cache)
    same = {f"hw-{k}": o for k, o in outcomes.items() if not k.startswith("sens-")} if fidelity == "hardware" else None
    md += "\n" + hardware_section(out, resume, overrides, same)
    paths = {"markdown": Path(out) / "campaign-ch5.md", "html": Path(out) / "campaign-ch5.html"}
    write_report(with_contents(md), paths["markdown"], paths["html"], "adaptarm: thesis chapter 5 in simulation", math=True,
                 interactive=cache.twins, scripts=(plotly_asset(cache),))
    return outcomes, paths, md

