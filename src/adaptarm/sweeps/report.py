"""The robustness report of a sweep: ``adaptarm sweep-report DIR`` (Markdown + HTML with PNG figures).

* what was swept, in words: the varied settings with their units and distributions, the model error,
  the metric and the requirement;
* per controller: runs, divergences, the metric's median / 90th percentile / maximum (per joint for a
  per-joint error metric) and the share of runs that meet the requirement;
* a map of the metric over two swept settings per controller (and per joint for a per-joint error
  metric), each panel with its own colour scale, diverged points crossed out and the requirement's
  boundary drawn where the spec (``requirement``) or ``--require`` states one; in the HTML, the map's
  interactive twin (plotly, :func:`adaptarm.reports.interactive.heatmap_figure`: zoom, and a hover with
  the swept values, the metric and the runs), drawn offline from ``plotly.min.js`` beside the report and
  ``fig/map.plotly.js`` beside the PNG, which stays for the Markdown and for a browser without JavaScript;
* the distribution of the metric per controller;
* the diverged runs, and the worst runs with the commands that replay them (wrapped to fit the page,
  paths relative to the sweep folder).

Joints are numbered from 1 in everything the report shows (``max_error_deg2`` is joint 2); a sweep key
indexes the setting's list from 0 (``delta[0]`` is joint 1's entry) and is shown with its joint.

Per-joint metrics as one number: the integrals (``ise``, ``ist``, ``ist_applied``: names that start
with ``ise`` or ``ist``) are summed over the joints (the integral of the squared norm); every other
per-joint metric (``rms_error_deg``, ``max_error_deg``, the fractions) is the worst joint's (the
maximum over the joints): a sum of peak errors means nothing.
"""

from __future__ import annotations

import json
import math
import os
import re
import shlex
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import atomic_write_bytes
from ..errors import ParameterError
from ..reports.artifacts import ArtifactCache
from ..reports.common import plotly_asset
from ..reports.interactive import figure_script
from ..reports.render import save_figure, table_md, write_report
from .execute import load_runs, read_sweep_json

# units of the table's metrics ("" for a count or a fraction); a name not listed takes the unit of the
# longest listed name it starts with (a windowed ``max_error_deg_...`` is in degrees)
METRIC_UNITS: dict[str, str] = {
    "ise": "rad^2 s", "ist": "N^2 m^2 s", "ist_applied": "N^2 m^2 s", "rms_error_deg": "deg", "max_error_deg": "deg",
    "average_error_deg": "deg", "rms_norm_error_deg": "deg", "saturation_fraction": "", "rate_limit_fraction": "",
    "joint_limit_fraction": "", "bound_enforcements": "", "delta_hat_final": "", "wall_time_s": "s",
    "diverged_time": "s", "window_start": "s",
}
WINDOW = "window_"  # the metrics over the window t >= metrics_from: window_max_error_deg1, ...
_KEY = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)\[(?P<index>[0-9]+)\]$")
COMMAND_WIDTH = 96  # characters per line of a replay command (fits the HTML page and a terminal)


def _base(metric: str) -> str:
    """A metric's name without its joint number and window prefix (``window_max_error_deg2``:
    ``max_error_deg``)."""
    if metric in METRIC_UNITS:
        return metric
    base = metric.rstrip("0123456789")
    return base[len(WINDOW):] if base.startswith(WINDOW) else base


def metric_unit(metric: str) -> str:
    """The unit of a metric or a per-joint column (``max_error_deg2``: ``deg``); "" when it has none."""
    base = _base(metric)
    known = [name for name in METRIC_UNITS if base.startswith(name)]
    return METRIC_UNITS[max(known, key=len)] if known else ""


def _with_unit(text: str, unit: str) -> str:
    return f"{text} [{unit}]" if unit else text


def additive(metric: str) -> bool:
    """Whether a per-joint metric adds up over the joints (an integral of a squared signal)."""
    return _base(metric).startswith(("ise", "ist"))


def _joint_columns(df: pd.DataFrame, metric: str) -> list[str]:
    cols = [c for c in df.columns if c.startswith(metric) and c[len(metric):].isdigit()]
    return sorted(cols, key=lambda c: int(c[len(metric):]))


def metric_column(df: pd.DataFrame, metric: str, option: str = "--metric") -> pd.Series:
    """A metric by name, one number per run: a column (``ise1``, ``average_error_deg``), or a per-joint
    metric summed over the joints when it is an integral (``ise``, ``ist``) and else the worst joint's
    (``max_error_deg``: the largest over the joints); NaN where any joint's value is missing.  An
    unknown name is a ParameterError naming ``option`` and the valid names."""
    if metric in df.columns:
        return df[metric].astype(float)
    joints = _joint_columns(df, metric)
    if not joints:
        valid = sorted({c.rstrip("0123456789") for c in df.columns if df[c].dtype.kind == "f"})
        raise ParameterError(option, f"unknown metric {metric!r}; valid: {', '.join(valid)}")
    values = df[joints].astype(float)
    if additive(metric):
        return values.sum(axis=1, min_count=len(joints))
    return values.max(axis=1, skipna=False)


def meets(df: pd.DataFrame, requirement: dict[str, float]) -> pd.Series:
    """Runs that did not diverge and whose every named metric is at most its bound (a per-joint
    metric on every joint)."""
    ok = ~df["diverged"].astype(bool) & (df["error"].fillna("") == "")
    for metric, bound in requirement.items():
        cols = [metric] if metric in df.columns else _joint_columns(df, metric)
        if not cols:
            metric_column(df, metric, "--require")  # raises, naming the valid metrics
        for col in cols:
            ok &= df[col].astype(float).le(float(bound)).fillna(False)
    return ok


# -- words and labels ------------------------------------------------------------------------------


def _setting_units(scenario: str) -> dict[str, str]:
    """Each setting's unit, from the scenario's description (empty when the scenario cannot be built
    here, e.g. a moved URDF file: the report then shows no setting units)."""
    from ..scenarios import get_scenario
    from ..scenarios.registry import describe_settings

    try:
        return {s["name"]: s["unit"] for s in describe_settings(get_scenario(scenario))}
    except (ParameterError, OSError):
        return {}


def key_label(key: str, units: dict[str, str] | None = None, *, unit: bool = True) -> str:
    """A varied setting as the report shows it: ``delta[0]`` -> ``delta[0] (joint 1)``, with its unit."""
    units = units or {}
    if key.startswith("plant_error."):
        return f"{key} (relative)"
    match = _KEY.match(key)
    name = match.group("name") if match else key
    text = f"{key} (joint {int(match.group('index')) + 1})" if match else key
    return _with_unit(text, units.get(name, "")) if unit else text


def _metric_label(metric: str, joint: int | None, per_joint: list[str]) -> str:
    """``max_error_deg, joint 1 [deg]``, ``ise, summed over the joints [rad^2 s]``, ``ise1 (joint 1) ...``."""
    if joint is not None:
        text = f"{metric}, joint {joint}"
    elif per_joint:
        text = f"{metric}, {'summed over the joints' if additive(metric) else 'worst joint'}"
    elif metric[-1:].isdigit() and _base(metric) in METRIC_UNITS:
        text = f"{metric} (joint {int(metric[len(metric.rstrip('0123456789')):])})"
    else:
        text = metric
    return _with_unit(text, metric_unit(metric))


def _scenario_shown(scenario: str, folder: Path) -> str:
    """The scenario as the report shows it: a ``urdf:`` file's path relative to the sweep folder."""
    if scenario.startswith("urdf:") and os.path.isabs(scenario[5:]):
        return "urdf:" + os.path.relpath(scenario[5:], folder.resolve())
    return scenario


def _relative_command(command: str, scenario: str, shown: str) -> str:
    """A replay command with the scenario's path relative to the sweep folder."""
    if shown == scenario:
        return command
    parts = shlex.split(command)
    parts = [shown if p == scenario else p for p in parts]
    return " ".join(shlex.quote(p) for p in parts)


def wrap_command(command: str, width: int = COMMAND_WIDTH) -> str:
    """A replay command as shell lines of at most about ``width`` characters: one ``--set`` per line
    (``\\`` continuations), a long JSON value broken between its entries inside its quotes (JSON
    allows the line breaks, so the command sets exactly the same values).  A single entry longer than
    ``width`` stays whole on its line."""
    parts = shlex.split(command)
    head, rest = [], parts
    while rest and rest[0] != "--set":
        head.append(rest[0])
        rest = rest[1:]
    lines = [" ".join(shlex.quote(p) for p in head)]
    pairs = [rest[i:i + 2] for i in range(0, len(rest), 2)]
    for pair in pairs:
        if len(pair) != 2 or pair[0] != "--set":  # not the shape replay_command writes: keep it as it is
            lines.append(" ".join(shlex.quote(p) for p in pair))
            continue
        lines.append("--set " + _wrap_assignment(pair[1], width - 8))
    return " \\\n    ".join(lines)


def _wrap_assignment(item: str, width: int) -> str:
    """``key=value`` quoted for the shell, a JSON list or table longer than ``width`` over several lines."""
    quoted = shlex.quote(item)
    key, _, text = item.partition("=")
    if len(quoted) <= width:
        return quoted
    try:
        value = json.loads(text)
    except ValueError:
        return quoted
    if isinstance(value, dict):
        entries = [f"{json.dumps(k)}:{json.dumps(v, separators=(',', ':'))}" for k, v in value.items()]
        opening, closing = "{", "}"
    elif isinstance(value, list):
        entries = [json.dumps(v, separators=(",", ":")) for v in value]
        opening, closing = "[", "]"
    else:
        return quoted
    if "'" in item:  # single quotes cannot hold it: keep the one-line form shlex chose
        return quoted
    lines, line = [], f"'{key}={opening}"
    for i, entry in enumerate(entries):
        piece = entry + ("," if i < len(entries) - 1 else closing + "'")
        if len(line) + len(piece) > width and line.strip():
            lines.append(line)
            line = "      "  # inside the quotes: whitespace JSON ignores
        line += piece
    lines.append(line)
    return "\n".join(lines)


def _describe_dimension(dim: dict[str, Any], kind: str, units: dict[str, str]) -> str:
    key = dim["key"]
    label = key_label(key, units, unit=False)
    match = _KEY.match(key)
    unit = units.get(match.group("name") if match else key, "")
    u = f" {unit}" if unit else ""
    if kind == "grid":
        if dim.get("linspace") is not None:
            start, stop, count = dim["linspace"]
            return f"`{label}`: {count} values from {start:g} to {stop:g}{u}"
        values = dim["values"]
        shown = ", ".join(f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else json.dumps(v)
                          for v in values[:8])
        return f"`{label}`: {len(values)} values ({shown}{', ...' if len(values) > 8 else ''}){u}"
    if dim["dist"] == "normal":
        return f"`{label}`: normal, mean {dim['mean']:g}{u}, standard deviation {dim['std']:g}{u} (a draw per run)"
    name = "log-uniform" if dim["dist"] == "loguniform" else "uniform"
    return f"`{label}`: {name} in [{dim['low']:g}, {dim['high']:g}]{u} (a draw per run)"


def _describe_model_error(error: dict[str, Any], uncertain: list[str]) -> str:
    rel = 100.0 * float(error["relative"])
    how = (f"uniform in +-{rel:g} %" if error.get("dist", "uniform") == "uniform" else
           f"normal with a standard deviation of {rel:g} % (clipped at -95 % so that no parameter changes sign)")
    names = error.get("parameters") or uncertain
    which = (f"each of the {len(names)} uncertain plant parameters" if not error.get("parameters")
             else f"the plant parameters {', '.join(f'`{n}`' for n in names)}")
    listed = f" ({', '.join(f'`{n}`' for n in names)})" if not error.get("parameters") and names else ""
    return f"{which}{listed} off by a relative error drawn {how}, the controller's model nominal"


def _varied_table(rows: pd.DataFrame, varied: list[str], units: dict[str, str]) -> pd.DataFrame:
    """The varied settings of ``rows`` as table columns; more than three model-error columns become one,
    the largest error of each run (the replay command holds them all)."""
    errors = [k for k in varied if k.startswith("plant_error.")]
    keys = [k for k in varied if k in rows.columns and (len(errors) <= 3 or k not in errors)]
    table = rows[keys].rename(columns={k: key_label(k, units) for k in keys})
    if len(errors) > 3:
        values = rows[errors].astype(float)
        which = values.abs().idxmax(axis=1)
        table["largest plant error"] = [f"{name[len('plant_error.'):]} {100.0 * values.at[i, name]:+.3g} %"
                                        for i, name in which.items()]
    return table


def _summary_number(value: float) -> float | None:
    return None if not math.isfinite(value) else float(value)


# -- the report ------------------------------------------------------------------------------------


def write_sweep_report(folder: str | Path, *, metric: str | None = None, x: str | None = None, y: str | None = None,
                       requirement: dict[str, float] | None = None, worst: int = 10) -> Path:
    """Write ``report.md`` and ``report.html`` (and ``fig/*.png``) into ``folder``; returns the Markdown
    path (:func:`sweep_report` returns the summary as well)."""
    return Path(sweep_report(folder, metric=metric, x=x, y=y, requirement=requirement, worst=worst)["report"])


def sweep_report(folder: str | Path, *, metric: str | None = None, x: str | None = None, y: str | None = None,
                 requirement: dict[str, float] | None = None, worst: int = 10) -> dict[str, Any]:
    """Write the report of the sweep in ``folder`` and return its summary (what ``sweep-report --json``
    prints).

    Parameters
    ----------
    folder : the sweep's output folder (``sweep.json`` and ``runs.parquet``).
    metric : the metric to map and rank by (default: the spec's ``metric``); a per-joint column such as
        ``max_error_deg2`` (joint 2) selects one joint.
    x, y : the varied settings on the map's axes (default: the first two grids).
    requirement : ``{metric: bound}``, every bound to hold on every joint (default: the spec's
        ``requirement``; ``{}`` for none).
    worst : how many of the worst runs (and of the diverged ones) to list.

    Returns
    -------
    dict
        ``report``, ``html`` and ``figures`` (paths), ``interactive`` (the paths of the interactive maps'
        data files; none without a two-setting map), ``scenario`` (a URDF path relative to the folder),
        ``runs``, ``controllers``, ``varied``, ``metric`` (``name``, ``unit``, ``per_joint``,
        ``aggregate``: ``sum``, ``max`` or ``column``), ``requirement``, ``per_controller`` (``runs``,
        ``diverged``, ``diverged_fraction``, ``meets_requirement_fraction``, ``median``, ``p90``,
        ``max``, and ``joints``: the same per joint) and ``worst`` (``run``, ``controller``,
        ``varied``, ``value``, ``joints``, ``command``).  Missing numbers are None.
    """
    out = Path(folder)
    if not out.is_dir():
        raise ParameterError("DIR", f"{out} is not a folder (a sweep's --out folder)")
    info = read_sweep_json(out, "DIR")  # a damaged sweep.json or runs.parquet: one line naming the file
    df = load_runs(out)
    spec = info["spec"].model_dump(mode="json")
    if len(df) != info["n_runs"]:
        raise ParameterError("DIR", f"{out / 'runs.parquet'} holds {len(df)} runs, {out / 'sweep.json'} says "
                                    f"{info['n_runs']}; run 'adaptarm sweep' again to rebuild it")
    varied_here = [g["key"] for g in spec.get("grid", [])] + [r["key"] for r in spec.get("random", [])] + \
        (sorted(spec["points"][0]) if spec.get("points") else [])
    absent = [key for key in varied_here if key not in df.columns]
    if absent:
        raise ParameterError("DIR", f"{out / 'runs.parquet'} has no column {absent[0]!r}, a varied setting of its "
                                    "sweep.json; run 'adaptarm sweep' again to rebuild it")
    if metric is None:
        try:
            metric_column(df, spec.get("metric", "ise"))
        except ParameterError:
            raise ParameterError("DIR", f"{out / 'runs.parquet'} has no column for the sweep's metric "
                                        f"{spec.get('metric', 'ise')!r}; run 'adaptarm sweep' again to rebuild it") from None
    metric = metric or spec.get("metric", "ise")
    requirement = requirement if requirement is not None else dict(spec.get("requirement") or {})
    for name, bound in requirement.items():
        if not (isinstance(bound, (int, float)) and not isinstance(bound, bool) and math.isfinite(bound) and bound >= 0):
            raise ParameterError("--require", f"{name} needs a finite bound >= 0 (metrics are never negative), got {bound!r}")
    values = metric_column(df, metric)
    met = meets(df, requirement) if requirement else None
    grid_keys = [g["key"] for g in spec.get("grid", [])]
    point_keys = sorted(spec["points"][0]) if spec.get("points") else []
    varied = list(dict.fromkeys([*grid_keys, *point_keys, *(r["key"] for r in spec.get("random", [])),
                                 *(k for k in df.columns if k.startswith("plant_error."))]))
    random_keys = [r["key"] for r in spec.get("random", [])]
    x = x or (grid_keys[0] if grid_keys else random_keys[0] if random_keys else None)  # the grids first
    y = y or ([k for k in [*grid_keys, *random_keys] if k != x][:1] or [None])[0]
    for name, key in (("--x", x), ("--y", y)):
        if key is not None and key not in df.columns:
            raise ParameterError(name, f"not a varied setting of this sweep; valid: {', '.join(varied)}")
    if x is not None and x == y:
        raise ParameterError("--y", f"must differ from --x ({x!r})")

    scenario = spec["scenario"]
    shown = _scenario_shown(scenario, out)
    units = _setting_units(scenario)
    per_joint = [] if metric in df.columns else _joint_columns(df, metric)
    split = bool(per_joint) and not additive(metric)  # shown joint by joint
    unit = metric_unit(metric)
    controllers = list(dict.fromkeys(df["controller"]))
    diverged = df["diverged"].to_numpy(bool)
    figdir = out / "fig"
    figdir.mkdir(exist_ok=True)
    figures: list[str] = []
    twins: dict[str, str] = {}  # PNG -> its interactive twin's script, as the report links them

    # -- header: what was swept, in words
    draws = int(spec.get("draws", 1))
    lines = [f"# Sweep report: {shown}", "",
             f"{len(df)} runs of {', '.join(c.upper() for c in controllers)} on scenario `{shown}`; seed {spec['seed']}.", ""]
    facts = [f"Varied: {_describe_dimension(g, 'grid', units)}" for g in spec.get("grid", [])]
    if point_keys:
        facts.append(f"Varied together: {len(spec['points'])} points, each setting "
                     f"{', '.join(f'`{k}`' for k in point_keys)} (as many runs per point as the grids give)")
    facts += [f"Varied: {_describe_dimension(r, 'random', units)}" for r in spec.get("random", [])]
    if draws > 1:
        facts.append(f"{draws} draws per point, every controller on the same draws")
    if spec.get("model_error"):
        uncertain = [k[len("plant_error."):] for k in df.columns if k.startswith("plant_error.")]
        facts.append("Model error: " + _describe_model_error(spec["model_error"], uncertain))
    if spec.get("settings"):
        facts.append("Settings: " + ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in spec["settings"].items()))
    facts.append(f"Metric: `{metric}` [{unit}]" if unit else f"Metric: `{metric}`")
    if per_joint:
        facts[-1] += (" per joint, as one number summed over the joints (the integral of the squared norm)" if not split
                      else " per joint, ranked by the worst joint's")
    if metric.startswith(WINDOW):
        start = json.dumps(spec.get("settings", {}).get("metrics_from", "varied"))
        facts[-1] += f", over the window from `metrics_from` ({start}) to the end of the run"
    if requirement:
        facts.append("Requirement: " + ", ".join(f"`{k}` <= {v:g}{' ' + metric_unit(k) if metric_unit(k) else ''}"
                                                  for k, v in requirement.items())
                     + " on every joint, and no divergence")
    facts.append("Joints are numbered from 1; a sweep key indexes its setting's list from 0 (`delta[0]` is joint 1)")
    lines += [f"- {f}." for f in facts] + [""]

    # -- per controller
    summary_rows, per_controller = [], []
    for c in controllers:
        sel = (df["controller"] == c).to_numpy()
        kept = sel & ~diverged
        v = values[kept]
        entry: dict[str, Any] = {"controller": c, "runs": int(sel.sum()), "diverged": int(diverged[sel].sum()),
                                 "diverged_fraction": float(diverged[sel].mean())}
        row: dict[str, Any] = {"controller": c.upper(), "runs": entry["runs"], "diverged": entry["diverged"],
                               "diverged %": 100.0 * entry["diverged_fraction"]}
        stats = {"median": float(v.median()) if len(v) else math.nan, "p90": float(v.quantile(0.9)) if len(v) else math.nan,
                 "max": float(v.max()) if len(v) else math.nan}
        entry.update({k: _summary_number(s) for k, s in stats.items()})
        if not split:
            label = _metric_label(metric, None, per_joint)
            row.update({f"median {label}": stats["median"], f"90th pct {label}": stats["p90"], f"max {label}": stats["max"]})
        if per_joint:
            entry["joints"] = [{"joint": j + 1, **{k: _summary_number(float(s)) if len(df.loc[kept, col]) else None
                                                   for k, s in (("median", df.loc[kept, col].median()),
                                                                ("p90", df.loc[kept, col].quantile(0.9)),
                                                                ("max", df.loc[kept, col].max()))}}
                               for j, col in enumerate(per_joint)]
        if met is not None:
            entry["meets_requirement_fraction"] = float(met[sel].mean())
            row["meets requirement %"] = 100.0 * entry["meets_requirement_fraction"]
        summary_rows.append(row)
        per_controller.append(entry)
    lines += ["## Per controller", "", table_md(pd.DataFrame(summary_rows)), ""]
    if split:
        rows = [{"controller": e["controller"].upper(), "joint": j["joint"],
                 f"median {_with_unit(metric, unit)}": j["median"], f"90th pct {_with_unit(metric, unit)}": j["p90"],
                 f"max {_with_unit(metric, unit)}": j["max"]}
                for e in per_controller for j in e["joints"]]
        lines += [f"### `{metric}` per joint", "", "Diverged runs are left out.", "",
                  table_md(pd.DataFrame(rows).replace({None: np.nan})), ""]

    # -- maps
    panels = [(j + 1, df[col].astype(float)) for j, col in enumerate(per_joint)] if split else [(None, values)]
    if x is not None and y is not None:
        _map_figure(df, panels, controllers, x, y, grid_keys, spec, units, metric, per_joint, met, figdir / "map.png")
        figures.append("fig/map.png")
        on_grid = x in grid_keys and y in grid_keys
        how = ("The median over the draws at each point" if on_grid else "Every run as a point") + \
            "; each panel has its own colour scale; red crosses: diverged."
        if met is not None:
            how += (" Black line: the requirement's boundary (half the draws at a point meet it); the side that meets "
                    "it is hatched." if on_grid else " Circles: runs that meet the requirement; triangles: runs that do not.")
        # its interactive twin in the HTML; the bound is a contour of the mapped value only where that
        # value is what the requirement bounds (a joint's column, or the metric's own column)
        level = float(requirement[metric]) if metric in requirement and (split or not per_joint) else None
        figure = _interactive_map(df, panels, controllers, x, y, grid_keys, spec, units, metric, per_joint, met, level,
                                  f"{metric} over {key_label(x, units, unit=False)} x {key_label(y, units, unit=False)}")
        atomic_write_bytes(figdir / "map.plotly.js", figure_script(figure))
        twins["fig/map.png"] = "fig/map.plotly.js"
        how += (" In report.html the map is interactive (drag to zoom, double-click to zoom out, hover for the "
                "values and the runs" + ("; white line: the contour of the metric at the requirement's bound" if level is not None
                                         else "") + "); its colour scales are linear and it leaves diverged runs out"
                + (" (a blank cell: every draw there diverged)." if on_grid else "."))
        lines += [f"## Map of `{metric}` over `{key_label(x, units, unit=False)}` x `{key_label(y, units, unit=False)}`",
                  "", how, "", "![map](fig/map.png)", ""]
    elif x is not None:
        _line_figure(df, panels, controllers, x, units, metric, per_joint, requirement, spec, figdir / "map.png")
        figures.append("fig/map.png")
        lines += [f"## `{metric}` over `{key_label(x, units, unit=False)}`", "",
                  ("Every run as a point" if x not in grid_keys else "The median over the draws at each value") +
                  ", per controller; diverged runs are left out"
                  + ("; dashed: the requirement's bound." if metric in requirement else "."), "",
                  "![map](fig/map.png)", ""]

    # -- distributions
    _distribution_figure(df, panels, controllers, metric, per_joint, figdir / "distribution.png")
    figures.append("fig/distribution.png")
    lines += [f"## Distribution of `{metric}`", "", "Diverged runs are left out.", "",
              "![distribution](fig/distribution.png)", ""]

    # -- divergence
    div = df[diverged]
    lines += ["## Divergence", ""]
    if len(div):
        first = div.head(worst)
        shown_div = pd.concat([first[["run"]], first["controller"].str.upper(), _varied_table(first, varied, units),
                               first[["diverged_time", "diverged_signal"]].rename(
                                   columns={"diverged_time": "diverged at [s]", "diverged_signal": "signal"})], axis=1)
        lines += [f"{len(div)} runs diverged; the first {min(len(div), worst)}:", "", table_md(shown_div), ""]
    else:
        lines += ["No run diverged.", ""]

    # -- worst runs
    ranked = df[~diverged].assign(value=values[~diverged])
    ranked = ranked[np.isfinite(ranked["value"])].sort_values("value", ascending=False, kind="stable").head(worst)
    metric_cols = ([(col, _metric_label(metric, j + 1, per_joint)) for j, col in enumerate(per_joint)] if split
                   else [("value", _metric_label(metric, None, per_joint))])
    table = pd.concat([ranked[["run"]], ranked["controller"].str.upper(), _varied_table(ranked, varied, units)], axis=1)
    for col, label in metric_cols:
        table[label] = ranked[col].to_numpy(float)
    rank_note = " (ranked by the worst joint's)" if split else ""
    lines += [f"## The {len(ranked)} worst runs by `{metric}`{rank_note}", "", table_md(table), "",
              "Replay commands, to run in this folder (the sweep's; paths are relative to it):", "", "```sh"]
    worst_entries = []
    for _, row in ranked.iterrows():
        command = _relative_command(str(row["command"]), scenario, shown)
        lines += [f"# run {int(row['run'])}: {row['controller'].upper()}", wrap_command(command)]
        worst_entries.append({"run": int(row["run"]), "controller": row["controller"],
                              "varied": {k: (_summary_number(float(row[k])) if isinstance(row[k], (int, float, np.floating))
                                             else row[k]) for k in varied if k in df.columns},
                              "value": _summary_number(float(row["value"])),
                              "joints": [_summary_number(float(row[c])) for c in per_joint] if per_joint else None,
                              "command": command})
    lines += ["```", ""]
    md = out / "report.md"
    # plotly.js beside the report, written once per plotly version (the main report's asset cache)
    scripts = (plotly_asset(ArtifactCache(out)),) if twins else ()
    write_report("\n".join(lines), md, out / "report.html", f"Sweep report: {shown}", interactive=twins, scripts=scripts)
    return {"report": str(md), "html": str(out / "report.html"), "figures": [str(out / f) for f in figures],
            "interactive": [str(out / f) for f in twins.values()],
            "scenario": shown, "runs": len(df), "controllers": controllers, "varied": varied,
            "metric": {"name": metric, "unit": unit, "per_joint": bool(per_joint),
                       "aggregate": "column" if not per_joint else "sum" if additive(metric) else "max"},
            "requirement": {k: float(v) for k, v in requirement.items()}, "per_controller": per_controller,
            "worst": worst_entries}


# -- figures ---------------------------------------------------------------------------------------


def _norm(values: np.ndarray) -> Any:
    """One panel's colour scale: logarithmic when its values are positive and span a decade or more."""
    import matplotlib.colors as mcolors

    finite = values[np.isfinite(values)]
    if not len(finite):
        return mcolors.Normalize(0.0, 1.0)
    lo, hi = float(finite.min()), float(finite.max())
    if lo > 0 and hi >= 10 * lo:
        return mcolors.LogNorm(lo, hi)
    if hi == lo:  # one value: a scale around it, so that the colour bar is readable
        pad = abs(lo) * 0.05 or 1.0
        return mcolors.Normalize(lo - pad, hi + pad)
    return mcolors.Normalize(lo, hi)


def _axis(column: pd.Series) -> tuple[np.ndarray, list[str] | None]:
    """Positions of a varied setting on a map axis, and tick labels when it is not a number."""
    if column.dtype.kind in "fiu":
        return column.to_numpy(float), None
    labels = sorted(column.astype(str).unique())
    codes = {label: i for i, label in enumerate(labels)}
    return column.astype(str).map(codes).to_numpy(float), labels


def _log_keys(spec: dict[str, Any]) -> set[str]:
    return {r["key"] for r in spec.get("random", []) if r["dist"] == "loguniform"}


def _grid_cells(df: pd.DataFrame, sel: np.ndarray, xs: np.ndarray, ys: np.ndarray, panel: np.ndarray,
                met: pd.Series | None) -> pd.DataFrame:
    """One panel of a grid map, a row per grid point (``x``, ``y``): the median of the metric over its
    draws (``value``; a diverged run has no metric values), the share that diverged (``diverged``) and that meet the
    requirement (``met``), and its runs (``runs``, a tuple of run ids); the PNG and the interactive map
    both draw these."""
    diverged = df["diverged"].to_numpy(bool)[sel]
    cell = pd.DataFrame({"x": xs, "y": ys, "value": panel, "diverged": diverged,
                         "met": met.to_numpy(float)[sel] if met is not None else 0.0,
                         "run": df["run"].to_numpy(int)[sel]})
    return cell.groupby(["y", "x"]).agg(value=("value", "median"), diverged=("diverged", "mean"), met=("met", "mean"),
                                        runs=("run", tuple)).reset_index()


def _cell_hover(runs: tuple[int, ...], diverged: float, met: float | None) -> str:
    """A grid point's hover line: its runs (the first five of more), how many diverged, the requirement."""
    n = len(runs)
    if n == 1:
        text = f"run {runs[0]}" + ("; diverged" if diverged > 0 else "")
        return text + ("" if met is None else "; meets the requirement" if met > 0 else "; misses the requirement")
    text = f"runs {', '.join(map(str, runs[:5]))}{', ...' if n > 5 else ''} ({n} draws)"
    if diverged > 0:
        text += f"; {round(diverged * n)} of {n} diverged"
    return text + ("" if met is None else f"; requirement met by {round(met * n)} of {n}")


def _interactive_map(df: pd.DataFrame, panels: list[tuple[int | None, pd.Series]], controllers: list[str], x: str, y: str,
                     grid_keys: list[str], spec: dict[str, Any], units: dict[str, str], metric: str, per_joint: list[str],
                     met: pd.Series | None, level: float | None, title: str) -> Any:
    """The map's interactive twin (:func:`adaptarm.reports.interactive.heatmap_figure`): the same panels,
    rows and columns as the PNG, the same values (the grid's medians, or every run as a point), the
    requirement's bound as a contour of the metric (``level``, on a grid), the runs in the hover."""
    from ..reports.interactive import heatmap_figure

    axis = {key: _axis(df[key]) for key in (x, y)}

    def shown(key: str, positions: np.ndarray) -> np.ndarray:  # a setting that is no number: its labels
        labels = axis[key][1]
        return positions if labels is None else np.asarray(labels, dtype=object)[positions.astype(int)]

    entries, hover = [], []
    if x in grid_keys and y in grid_keys:
        gx, gy = np.unique(axis[x][0]), np.unique(axis[y][0])
        for joint, series in panels:
            for c in controllers:
                sel = (df["controller"] == c).to_numpy()
                cell = _grid_cells(df, sel, axis[x][0][sel], axis[y][0][sel], series.to_numpy(float)[sel], met)
                z = cell.pivot(index="y", columns="x", values="value").reindex(index=gy, columns=gx).to_numpy(float)
                text = np.full(z.shape, "", dtype=object)
                for row in cell.itertuples():
                    i, j = np.searchsorted(gy, row.y), np.searchsorted(gx, row.x)
                    text[i, j] = _cell_hover(row.runs, row.diverged, row.met if met is not None else None)
                entries.append((c.upper() if joint is None else f"{c.upper()}, joint {joint}", z,
                                _metric_label(metric, joint, per_joint)))
                hover.append(text)
        xs, ys, levels, logs = shown(x, gx), shown(y, gy), [] if level is None else [level], (False, False)
    else:  # a random dimension: every run that did not diverge as a point, a panel holding its controller's
        ok = ~df["diverged"].to_numpy(bool)
        runs = df["run"].to_numpy(int)
        good = met.to_numpy(bool) if met is not None else None
        for joint, series in panels:
            for c in controllers:
                z = np.where((df["controller"] == c).to_numpy() & ok, series.to_numpy(float), np.nan)
                entries.append((c.upper() if joint is None else f"{c.upper()}, joint {joint}", z,
                                _metric_label(metric, joint, per_joint)))
                hover.append(np.array([f"run {r}" + ("" if good is None else "; meets the requirement" if g else
                                                     "; misses the requirement")
                                       for r, g in zip(runs, good if good is not None else ok, strict=True)], dtype=object))
        drawn_log = _log_keys(spec)
        xs, ys, levels, logs = shown(x, axis[x][0]), shown(y, axis[y][0]), [], (x in drawn_log, y in drawn_log)
    return heatmap_figure(xs, ys, entries, xlabel=key_label(x, units), ylabel=key_label(y, units), title=title,
                          levels=levels, columns=len(controllers), hover=hover, log=logs)


def _map_figure(df: pd.DataFrame, panels: list[tuple[int | None, pd.Series]], controllers: list[str], x: str, y: str,
                grid_keys: list[str], spec: dict[str, Any], units: dict[str, str], metric: str, per_joint: list[str],
                met: pd.Series | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    rows, cols = len(panels), len(controllers)
    fig, axes = plt.subplots(rows, cols, figsize=(4.8 * cols, 3.9 * rows), squeeze=False)
    axis = {key: _axis(df[key]) for key in (x, y)}
    on_grid = x in grid_keys and y in grid_keys
    logs = _log_keys(spec)
    diverged = df["diverged"].to_numpy(bool)
    for r, (joint, series) in enumerate(panels):
        for k, c in enumerate(controllers):
            ax = axes[r][k]
            sel = (df["controller"] == c).to_numpy()
            xs, ys = axis[x][0][sel], axis[y][0][sel]
            panel = series.to_numpy(float)[sel]
            norm = _norm(panel[~diverged[sel]])
            mesh = None
            if on_grid:
                cell = _grid_cells(df, sel, xs, ys, panel, met)
                piv = cell.pivot(index="y", columns="x", values="value")
                gx, gy = piv.columns.to_numpy(float), piv.index.to_numpy(float)
                if np.isfinite(piv.to_numpy(float)).any():
                    mesh = ax.pcolormesh(gx, gy, piv.to_numpy(float), shading="nearest", norm=norm)
                bad = cell[cell["diverged"] > 0]
                ax.scatter(bad["x"], bad["y"], marker="x", color="red", s=30)
                if met is not None:
                    share = cell.pivot(index="y", columns="x", values="met").to_numpy(float)
                    _requirement_boundary(ax, gx, gy, share)
            else:  # a random dimension: every run as a point
                ok = ~diverged[sel]
                good = met.to_numpy(bool)[sel] if met is not None else np.ones(len(xs), bool)
                for mask, marker in ((ok & good, "o"), (ok & ~good, "^")):
                    if mask.any():
                        mesh = ax.scatter(xs[mask], ys[mask], c=panel[mask], norm=norm, s=18, marker=marker,
                                          edgecolors="k" if marker == "^" else "none", linewidths=0.4)
                ax.scatter(xs[~ok], ys[~ok], marker="x", color="red", s=30)
                for key, setter in ((x, ax.set_xscale), (y, ax.set_yscale)):
                    if key in logs:
                        setter("log")
            for key, ticks, labels_of, which in ((x, ax.set_xticks, ax.set_xticklabels, ax.xaxis),
                                                  (y, ax.set_yticks, ax.set_yticklabels, ax.yaxis)):
                labels = axis[key][1]
                if labels is not None:
                    ticks(range(len(labels)))
                    labels_of(labels)
                elif on_grid:  # a few grid values as the ticks, else a few round numbers: never crowded
                    values = np.unique(axis[key][0])
                    if len(values) <= 6:
                        ticks(values)
                        labels_of([f"{v:g}" for v in values])
                    else:
                        which.set_major_locator(MaxNLocator(5))
            ax.set_title(c.upper() if joint is None else f"{c.upper()}, joint {joint}")
            ax.set_xlabel(key_label(x, units))
            ax.set_ylabel(key_label(y, units))
            for key, which in ((x, ax.xaxis), (y, ax.yaxis)):
                if key in logs and not on_grid:
                    _plain_numbers(which)
            if mesh is not None:
                bar = fig.colorbar(mesh, ax=ax, label=_metric_label(metric, joint, per_joint))
                if isinstance(mesh.norm, matplotlib.colors.LogNorm):
                    _plain_numbers(bar.ax.yaxis)
            else:
                ax.text(0.5, 0.5, "every run diverged", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def _edges(centres: np.ndarray) -> np.ndarray:
    """The cell edges of ``nearest`` shading: midway between the grid values, half a step beyond the ends."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = (centres[1:] + centres[:-1]) / 2.0
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def _requirement_boundary(ax: Any, gx: np.ndarray, gy: np.ndarray, share: np.ndarray) -> None:
    """The requirement's boundary on a grid map: the cell edges between the points where at least half
    the draws meet it and those where fewer do, its side hatched; a panel that meets it everywhere or
    nowhere says so instead."""
    from matplotlib import patheffects
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    ok = np.where(np.isfinite(share), share, 0.0) >= 0.5  # rows: y, columns: x
    if ok.all() or not ok.any():
        ax.text(0.02, 0.98, f"requirement met {'everywhere' if ok.all() else 'nowhere'}", transform=ax.transAxes,
                ha="left", va="top", fontsize=8, bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
        return
    ex, ey = _edges(gx), _edges(gy)
    segments = []
    for i in range(ok.shape[0]):
        for j in range(ok.shape[1]):
            if j + 1 < ok.shape[1] and ok[i, j] != ok[i, j + 1]:
                segments.append([(ex[j + 1], ey[i]), (ex[j + 1], ey[i + 1])])
            if i + 1 < ok.shape[0] and ok[i, j] != ok[i + 1, j]:
                segments.append([(ex[j], ey[i + 1]), (ex[j + 1], ey[i + 1])])
            if ok[i, j]:
                ax.add_patch(Rectangle((ex[j], ey[i]), ex[j + 1] - ex[j], ey[i + 1] - ey[i], fill=False, hatch="//",
                                       edgecolor="white", linewidth=0, alpha=0.7))
    lines = LineCollection(segments, colors="white", linewidths=2.0)
    lines.set_path_effects([patheffects.withStroke(linewidth=3.5, foreground="black")])
    ax.add_collection(lines)


def _plain_numbers(axis: Any) -> None:
    """Tick labels of a logarithmic axis or colour bar as plain numbers (``200``, ``0.01``); the minor
    ones labelled at 2, 3, 5 and 7 within a decade, at 2 and 5 over up to three, none beyond (never
    crowded)."""
    from matplotlib.ticker import FuncFormatter

    def minor(value: float, _: Any) -> str:
        lo, hi = sorted(axis.get_view_interval())
        span = math.log10(hi / lo) if lo > 0 and hi > 0 else math.inf
        lead = round(value / 10 ** math.floor(math.log10(value))) if value > 0 else 0
        shown = (2, 3, 5, 7) if span <= 1 else (2, 5) if span <= 3 else ()
        return f"{value:g}" if lead in shown else ""

    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(FuncFormatter(minor))


def _line_figure(df: pd.DataFrame, panels: list[tuple[int | None, pd.Series]], controllers: list[str], x: str,
                 units: dict[str, str], metric: str, per_joint: list[str], requirement: dict[str, float],
                 spec: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 3.4 * len(panels)), squeeze=False)
    xs, labels = _axis(df[x])
    diverged = df["diverged"].to_numpy(bool)
    drawn = x in {r["key"] for r in spec.get("random", [])}  # a value per run: points, not a line
    for (joint, series), ax in zip(panels, axes[:, 0], strict=True):
        for c in controllers:
            sel = (df["controller"] == c).to_numpy() & ~diverged
            if drawn:
                ax.scatter(xs[sel], series.to_numpy(float)[sel], s=14, label=c.upper())
                continue
            line = pd.DataFrame({"x": xs[sel], "v": series.to_numpy(float)[sel]}).groupby("x")["v"].median()
            ax.plot(line.index, line.to_numpy(), marker="o", label=c.upper())
        if x in _log_keys(spec):
            ax.set_xscale("log")
            _plain_numbers(ax.xaxis)
        if metric in requirement:
            ax.axhline(requirement[metric], color="k", linestyle="--", linewidth=1, label="requirement")
        if labels is not None:
            ax.set_xticks(range(len(labels)))
            ax.set_xticklabels(labels)
        ax.set_xlabel(key_label(x, units))
        ax.set_ylabel(_metric_label(metric, joint, per_joint))
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def _distribution_figure(df: pd.DataFrame, panels: list[tuple[int | None, pd.Series]], controllers: list[str],
                         metric: str, per_joint: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 3.2 * len(panels)), squeeze=False)
    diverged = df["diverged"].to_numpy(bool)
    for (joint, series), ax in zip(panels, axes[:, 0], strict=True):
        values = series.to_numpy(float)
        kept = values[~diverged & np.isfinite(values)]
        log_scale = len(kept) > 0 and bool((kept > 0).all()) and float(kept.max()) >= 10 * float(kept.min())
        for c in controllers:
            v = values[(df["controller"] == c).to_numpy() & ~diverged]
            v = v[np.isfinite(v)]
            if len(v):
                ax.hist(np.log10(v) if log_scale else v, bins=40, histtype="step", label=c.upper())
        label = _metric_label(metric, joint, per_joint)
        ax.set_xlabel(f"log10 of {label}" if log_scale else label)
        ax.set_ylabel("runs")
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


__all__ = ["METRIC_UNITS", "additive", "key_label", "meets", "metric_column", "metric_unit", "sweep_report",
           "wrap_command", "write_sweep_report"]
