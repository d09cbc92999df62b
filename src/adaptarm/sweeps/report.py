"""The robustness report of a sweep: ``adaptarm sweep-report DIR`` (Markdown + HTML with PNG figures).

* a map of a metric over two swept dimensions per controller (median over the draws at each grid
  point; diverged points marked with a cross);
* the distribution of each metric per controller;
* the divergence region (share of diverged runs per controller, and on the map);
* the share of runs that meet a tracking requirement (``requirement`` in the spec, or ``--require``);
* the worst runs with the commands that replay them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParameterError
from ..reports.render import save_figure, table_md, write_report
from .execute import load_runs, read_sweep_json


def metric_column(df: pd.DataFrame, metric: str, option: str = "--metric") -> pd.Series:
    """A metric by name: a column (``ise1``), or a per-joint metric summed over the joints (``ise``);
    an unknown one is a ParameterError naming ``option``."""
    if metric in df.columns:
        return df[metric].astype(float)
    joints = _joint_columns(df, metric)
    if not joints:
        valid = sorted({c.rstrip("0123456789") for c in df.columns if df[c].dtype.kind == "f"})
        raise ParameterError(option, f"unknown metric {metric!r}; valid: {', '.join(valid)}")
    return df[joints].astype(float).sum(axis=1, min_count=len(joints))


def _joint_columns(df: pd.DataFrame, metric: str) -> list[str]:
    return [c for c in df.columns if c.startswith(metric) and c[len(metric):].isdigit()]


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


def _axis(column: pd.Series) -> tuple[np.ndarray, list[str] | None]:
    """Positions of a varied setting on a map axis, and tick labels when it is not a number."""
    if column.dtype.kind in "fiu":
        return column.to_numpy(float), None
    labels = sorted(column.astype(str).unique())
    codes = {label: i for i, label in enumerate(labels)}
    return column.astype(str).map(codes).to_numpy(float), labels


def write_sweep_report(folder: str | Path, *, metric: str | None = None, x: str | None = None, y: str | None = None,
                       requirement: dict[str, float] | None = None, worst: int = 10) -> Path:
    """Write ``report.md`` and ``report.html`` (and ``fig/*.png``) into ``folder``; returns the Markdown path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    values = metric_column(df, metric)
    grid_keys = [g["key"] for g in spec.get("grid", [])]
    varied = grid_keys + [r["key"] for r in spec.get("random", [])]
    x = x or (grid_keys[0] if grid_keys else None)
    y = y or (grid_keys[1] if len(grid_keys) > 1 else None)
    for name, key in (("--x", x), ("--y", y)):
        if key is not None and key not in df.columns:
            raise ParameterError(name, f"not a varied setting of this sweep; valid: {', '.join(varied)}")
    if x is not None and x == y:
        raise ParameterError("--y", f"must differ from --x ({x!r})")
    figdir = out / "fig"
    figdir.mkdir(exist_ok=True)
    controllers = list(dict.fromkeys(df["controller"]))
    error = f"; model error {spec['model_error']}" if spec.get("model_error") else ""
    lines = [f"# Sweep report: {spec['scenario']}", "",
             (f"{len(df)} runs: {', '.join(controllers)}; varied: {', '.join(varied) or 'nothing'}{error}; "
              f"seed {spec['seed']}."), "",
             f"Metric: `{metric}` (per-joint metrics summed over the joints).", ""]

    # summary per controller
    rows = []
    for c in controllers:
        sel = df["controller"] == c
        v = values[sel & ~df["diverged"]]
        rows.append({"controller": c, "runs": int(sel.sum()), "diverged": int(df.loc[sel, "diverged"].sum()),
                     "diverged %": 100.0 * float(df.loc[sel, "diverged"].mean()),
                     f"median {metric}": float(v.median()) if len(v) else np.nan,
                     f"90th pct {metric}": float(v.quantile(0.9)) if len(v) else np.nan,
                     f"max {metric}": float(v.max()) if len(v) else np.nan,
                     **({"meets requirement %": 100.0 * float(meets(df[sel], requirement).mean())} if requirement else {})})
    lines += ["## Per controller", "", table_md(pd.DataFrame(rows)), ""]
    if requirement:
        lines += ["Requirement: " + ", ".join(f"`{k}` <= {v:g}" for k, v in requirement.items())
                  + " (a per-joint metric on every joint) and no divergence.", ""]

    # maps
    if x is not None and y is not None:
        fig, axes = plt.subplots(1, len(controllers), figsize=(4.6 * len(controllers), 4.0), squeeze=False)
        finite = values[np.isfinite(values)]
        vmin, vmax = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
        # one colour scale for all controllers (comparable maps), logarithmic when it spans a decade or more
        norm = (matplotlib.colors.LogNorm(vmin, vmax) if vmin > 0 and vmax >= 10 * vmin
                else matplotlib.colors.Normalize(vmin, vmax))
        axis = {key: _axis(df[key]) for key in (x, y)}
        on_grid = x in grid_keys and y in grid_keys
        for ax, c in zip(axes[0], controllers, strict=True):
            sel = df["controller"] == c
            xs, ys = axis[x][0][sel], axis[y][0][sel]
            if on_grid:
                cell = pd.DataFrame({"x": xs, "y": ys, "value": values[sel], "diverged": df.loc[sel, "diverged"]})
                cell = cell.groupby(["y", "x"]).agg(value=("value", "median"), diverged=("diverged", "mean")).reset_index()
                piv = cell.pivot(index="y", columns="x", values="value")
                mesh = ax.pcolormesh(piv.columns.to_numpy(float), piv.index.to_numpy(float), piv.to_numpy(float),
                                     shading="nearest", norm=norm)
                bad = cell[cell["diverged"] > 0]
                ax.scatter(bad["x"], bad["y"], marker="x", color="red", s=30)
            else:  # a random dimension: every run as a point
                ok = ~df.loc[sel, "diverged"].to_numpy(bool)
                mesh = ax.scatter(xs[ok], ys[ok], c=values[sel][ok], norm=norm, s=14)
                ax.scatter(xs[~ok], ys[~ok], marker="x", color="red", s=30)
            for key, set_ticks in ((x, (ax.set_xticks, ax.set_xticklabels)), (y, (ax.set_yticks, ax.set_yticklabels))):
                labels = axis[key][1]
                if labels is not None:
                    set_ticks[0](range(len(labels)))
                    set_ticks[1](labels)
            ax.set_title(c.upper())
            ax.set_xlabel(x)
            ax.set_ylabel(y)
            fig.colorbar(mesh, ax=ax, label=metric)
        fig.tight_layout()
        save_figure(fig, figdir / "map.png")
        plt.close(fig)
        how = ("Median over the draws at each point" if on_grid else "Every run as a point") + \
            "; red crosses: diverged."
        lines += [f"## Map of `{metric}` over `{x}` x `{y}`", "", how, "", "![map](fig/map.png)", ""]

    # distributions: one scale for the whole figure
    fig, ax = plt.subplots(figsize=(7, 3.6))
    kept = values[~df["diverged"].to_numpy(bool) & np.isfinite(values)]
    log_scale = len(kept) > 0 and bool((kept > 0).all()) and float(kept.max()) >= 10 * float(kept.min())
    for c in controllers:
        v = values[(df["controller"] == c) & ~df["diverged"]]
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(np.log10(v) if log_scale else v, bins=40, histtype="step", label=c.upper())
    ax.set_xlabel(f"log10 {metric}" if log_scale else metric)
    ax.set_ylabel("runs")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, figdir / "distribution.png")
    plt.close(fig)
    lines += [f"## Distribution of `{metric}`", "", "Diverged runs are left out.", "", "![distribution](fig/distribution.png)", ""]

    # divergence region
    div = df[df["diverged"]]
    lines += ["## Divergence", ""]
    if len(div):
        cols = ["controller", *[k for k in varied if k in df.columns], "diverged_time", "diverged_signal"]
        lines += [f"{len(div)} runs diverged; the first {min(len(div), worst)}:", "",
                  table_md(div[cols].head(worst)), ""]
    else:
        lines += ["No run diverged.", ""]

    # worst runs
    ok = df[~df["diverged"]].assign(value=values)
    ok = ok[np.isfinite(ok["value"])].sort_values("value", ascending=False).head(worst)
    lines += [f"## The {len(ok)} worst runs by `{metric}`", "",
              table_md(ok[["run", "controller", *[k for k in varied if k in df.columns], "value"]].rename(
                  columns={"value": metric})), "", "Replay commands:", "", "```"]
    lines += [*ok["command"].tolist(), "```", ""]
    md = out / "report.md"
    write_report("\n".join(lines), md, out / "report.html", f"Sweep report: {spec['scenario']}")
    return md


__all__ = ["meets", "metric_column", "write_sweep_report"]
