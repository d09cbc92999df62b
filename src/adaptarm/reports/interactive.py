"""Interactive figures (plotly) for the HTML reports: time traces with zoom, pan and hover, and maps.

The Markdown reports keep their PNG figures (:mod:`.render`, :func:`~.render.save_figure`); the HTML
twin shows, in place of a PNG that has an interactive figure, the same panels drawn by plotly.js in the
browser.  Everything works offline: plotly.js is written once beside the report (``plotly.min.js``, from
the plotly package, no network), each figure's data is a small script file beside its PNG
(``<name>.plotly.js``) that the page loads when the figure scrolls into view, so that a long report
opens at once; where JavaScript is off or the files are missing the PNG stays.

Values are sent as 32-bit floats (7 significant digits: more than a hover shows, and half the size).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import plotly.graph_objects as go

    from ..simulation.result import SimulationResult

PLOTLY_JS = "plotly.min.js"
PANEL_HEIGHT = 230  # px per panel: 2 degrees of error stay readable, 100 s span the page's width
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
JOINTS_QARM = ("shoulder", "elbow")


@dataclass
class Line:
    """One curve of a panel: ``y`` over the figure's time axis; ``right``: on the panel's second y-axis."""

    name: str
    y: np.ndarray
    colour: str
    dash: str | None = None
    right: bool = False


@dataclass
class Panel:
    """One row of a trace figure: its curves, y-axis titles, horizontal reference levels."""

    ylabel: str
    lines: list[Line] = field(default_factory=list)
    right_label: str | None = None
    right_range: tuple[float, float] | None = None
    levels: list[tuple[float, str]] = field(default_factory=list)  # (value, colour), dotted


def _time_axis(t: np.ndarray) -> dict[str, Any]:
    """``x0``/``dx`` for an evenly sampled trace (no time array to send), else the times themselves."""
    t = np.asarray(t, dtype=float)
    if t.size > 1:
        step = (t[-1] - t[0]) / (t.size - 1)
        if step > 0 and np.max(np.abs(np.diff(t) - step)) <= 1e-6 * step:
            return {"x0": float(t[0]), "dx": float(step)}
    return {"x": t}


def traces_figure(t: np.ndarray, panels: Sequence[Panel], title: str) -> go.Figure:
    """A figure of stacked panels over a shared time axis, one legend per panel beside it (off the data).

    Parameters
    ----------
    t : (N,) array
        Sample times [s].
    panels : sequence of Panel
        Top to bottom.
    title : str
        Figure title.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    from plotly.subplots import make_subplots

    rows = len(panels)
    specs = [[{"secondary_y": p.right_label is not None}] for p in panels]
    height = PANEL_HEIGHT * rows + 120
    fig = make_subplots(rows=rows, cols=1, shared_xaxes=True, vertical_spacing=40 / height, specs=specs)
    x = _time_axis(t)
    right = any(p.right_label for p in panels)
    for row, panel in enumerate(panels, start=1):
        legend = "legend" if row == 1 else f"legend{row}"
        for line in panel.lines:
            fig.add_trace(
                {"type": "scatter", "mode": "lines", "name": line.name, "y": np.asarray(line.y, dtype=np.float32),
                 "line": {"color": line.colour, "width": 1.2, "dash": line.dash or "solid"}, "legend": legend,
                 "hovertemplate": "%{y:.5g}", **x},
                row=row, col=1, secondary_y=line.right if panel.right_label else None)
        for value, colour in panel.levels:
            fig.add_hline(y=value, line={"color": colour, "width": 0.8, "dash": "dot"}, row=row, col=1)
        fig.update_yaxes(title_text=panel.ylabel, row=row, col=1, secondary_y=False if panel.right_label else None)
        if panel.right_label:
            fig.update_yaxes(title_text=panel.right_label, row=row, col=1, secondary_y=True, showgrid=False, tickmode="auto",
                             range=list(panel.right_range) if panel.right_range else None)
        domain = fig.get_subplot(row, 1).yaxis.domain
        fig.layout[legend] = {"x": 1.08 if right else 1.01, "y": domain[1], "yanchor": "top", "xanchor": "left",
                              "font": {"size": 11}, "bgcolor": "rgba(255,255,255,0)"}
    fig.update_xaxes(showgrid=True, gridcolor="#e5e5e5", zeroline=False, showline=True, linecolor="#888", mirror=True)
    fig.update_yaxes(showgrid=True, gridcolor="#e5e5e5", zeroline=False, showline=True, linecolor="#888", mirror=True)
    fig.update_xaxes(title_text="t [s]", row=rows, col=1)
    fig.update_layout(template="none", title={"text": title, "x": 0.5, "xanchor": "center"}, hovermode="x unified",
                      height=height, margin={"l": 70, "r": 240, "t": 60, "b": 50},
                      font={"family": "system-ui, sans-serif", "size": 12}, plot_bgcolor="white", paper_bgcolor="white")
    return fig


def _estimates_delta(res: SimulationResult) -> bool:
    from ..analysis.plots import estimates_delta

    return estimates_delta(res)


def _torque_panel(res: SimulationResult, j: int, name: str) -> Panel:
    ideal = res.duty is None
    panel = Panel(f"{name} torque [N m]", [
        Line("commanded τ", res.tau[:, j], COLOURS[0]),
        Line("delivered Λτ" if ideal else "delivered (motor)", res.tau_applied[:, j], COLOURS[1])])
    if not ideal:
        limit = (res.meta.get("actuation") or {}).get("pwm_limit")
        panel.lines.append(Line("PWM duty (right)", res.duty[:, j], COLOURS[2], "dash", right=True))  # type: ignore[index]
        panel.right_label = "PWM duty [-]"
        if limit:  # the saturation band, as in the PNG: an auto-scaled duty would lie on the torque
            panel.right_range = (-1.05 * float(limit), 1.05 * float(limit))
    return panel


def _parameter_panels(res: SimulationResult) -> list[Panel]:
    from ..analysis.plots import parameter_groups

    true = res.meta.get("true_parameters") or {}
    panels = []
    for unit, indices in parameter_groups(res):
        panel = Panel("φ̂" + (f" [{unit}]" if unit else "") + (" (dotted: true)" if true else ""))
        for n, k in enumerate(indices):
            name = res.parameter_names[k] if k < len(res.parameter_names) else f"phi{k + 1}"
            colour = COLOURS[n % len(COLOURS)]
            panel.lines.append(Line(f"φ̂ {name}", res.phi_hat[:, k], colour))
            if name in true:
                panel.levels.append((float(true[name]), colour))
        panels.append(panel)
    return panels


def _delta_panel(res: SimulationResult, names: Sequence[str]) -> Panel:
    panel = Panel("δ̂")
    for j, name in enumerate(names):
        panel.lines.append(Line(f"δ̂ {name}", res.delta_hat[:, j], COLOURS[j % len(COLOURS)]))
        panel.lines.append(Line(f"δ {name} (true)", res.delta[:, j], COLOURS[j % len(COLOURS)], "dot"))
    return panel


def case_panels(res: SimulationResult) -> list[Panel]:
    """The panels of the chapter 5 case figure (:func:`adaptarm.reports.ch5.plot_case`), one per row."""
    names = JOINTS_QARM
    angle, velocity, error = Panel("joint angle [deg]"), Panel("joint velocity [rad/s]"), Panel("joint error [deg]")
    for j, name in enumerate(names):
        colour = COLOURS[j]
        angle.lines += [Line(name, np.degrees(res.q[:, j]), colour), Line(f"{name} desired", np.degrees(res.qd[:, j]), colour, "dash")]
        velocity.lines.append(Line(name, res.dq[:, j], colour))
        error.lines.append(Line(name, np.degrees(res.e[:, j]), colour))
    panels = [angle, velocity, error]
    if _estimates_delta(res):
        panels.append(_delta_panel(res, names))
    panels += [_torque_panel(res, j, name) for j, name in enumerate(names)]
    return panels + _parameter_panels(res)


def result_panels(res: SimulationResult, kind: str) -> list[Panel]:
    """The panels of ``res.plot(kind)`` for ``kind`` in ``tracking``, ``torque``, ``estimates``."""
    names = [f"joint {j + 1}" for j in range(res.n_joints)]
    if kind == "tracking":
        panels = []
        for j, name in enumerate(names):
            panels.append(Panel(f"{name} [deg]", [Line(f"q{j + 1} desired", np.degrees(res.qd[:, j]), "#000000", "dash"),
                                                  Line(f"q{j + 1}", np.degrees(res.q[:, j]), COLOURS[0])]))
            panels.append(Panel(f"e{j + 1} [deg]", [Line(f"e{j + 1}", np.degrees(res.e[:, j]), COLOURS[0])]))
        return panels
    if kind == "torque":
        return [_torque_panel(res, j, name) for j, name in enumerate(names)]
    if kind == "estimates":
        panels = _parameter_panels(res)
        if _estimates_delta(res):
            delta = _delta_panel(res, names)
            settings = res.meta.get("controller_settings", {}) or {}
            for key in ("delta_min", "delta_max"):
                delta.levels += [(float(v), "#808080") for v in sorted(set(settings.get(key, []) or []))]
            panels.append(delta)
        return panels
    from ..errors import ParameterError

    raise ParameterError("kind", f"must be one of tracking, torque, estimates, got {kind!r}")


def _axis_values(values: np.ndarray | Sequence[Any]) -> np.ndarray | list[str]:
    """A map axis as plotly takes it: floats, or the labels of a setting that is not a number (categories)."""
    array = np.asarray(values)
    return array.astype(float) if array.dtype.kind in "biuf" else [str(v) for v in array]


def _take(values: np.ndarray | list[str], keep: np.ndarray) -> np.ndarray | list[str]:
    """The entries of an axis (numbers or labels) where ``keep`` is true."""
    return values[keep] if isinstance(values, np.ndarray) else [v for v, k in zip(values, keep, strict=True) if k]


def heatmap_figure(x: np.ndarray, y: np.ndarray, panels: Sequence[tuple[str, np.ndarray, str]], *, xlabel: str,
                   ylabel: str, title: str, levels: Sequence[float] = (), columns: int | None = None,
                   hover: Sequence[np.ndarray] | None = None, log: tuple[bool, bool] = (False, False)) -> go.Figure:
    """Maps of a sweep side by side, each with its own colour scale and bar (one per controller or metric).

    Parameters
    ----------
    x, y : 1-D arrays
        The grid's axes (``len(x)`` columns, ``len(y)`` rows), numbers or labels (a setting that is not a
        number).  For scattered points (a random dimension) instead: a value per point, ``len(x) == len(y)``.
    panels : sequence of (title, z, colour-bar title)
        On a grid, ``z`` of shape ``(len(y), len(x))``; NaN cells are left blank.  For scattered points,
        ``z`` of shape ``(len(x),)``, a marker per finite value (NaN points are not drawn).
    xlabel, ylabel, title : str
        Axis titles (with units) and the figure's title; the hover repeats them.
    levels : sequence of float
        Contour levels drawn on every panel (a requirement), none by default; a grid's only
        (``ValueError`` with scattered points, which have no surface to contour).
    columns : int, optional
        Panels per row (the rest wrap to further rows); default: all in one row.
    hover : sequence of arrays of str, optional
        Per panel, a line per cell or point (the shape of its ``z``) added to the hover, e.g. the runs.
    log : (bool, bool)
        Logarithmic x and y axes (values drawn log-uniformly).

    Returns
    -------
    plotly.graph_objects.Figure
    """
    from plotly.subplots import make_subplots

    n = len(panels)
    cols = n if columns is None else max(1, min(int(columns), n))
    rows = -(-n // cols)
    height = 460 if rows == 1 else 360 * rows + 100
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[p[0] for p in panels],
                        horizontal_spacing=0.12 if cols > 1 else 0.0, vertical_spacing=110 / height if rows > 1 else 0.0)
    xs, ys = _axis_values(x), _axis_values(y)
    fx = ":.4g" if isinstance(xs, np.ndarray) else ""  # a label is shown as it is
    fy = ":.4g" if isinstance(ys, np.ndarray) else ""
    for k, (_, z, bar) in enumerate(panels):
        row, col = k // cols + 1, k % cols + 1
        z = np.asarray(z, dtype=float)
        scattered = z.ndim == 1
        if scattered and levels:
            raise ValueError("levels: scattered points have no surface to contour; give a grid or no levels")
        sub = fig.get_subplot(row, col)
        ydom = sub.yaxis.domain
        # the bar's title along it (a title above it would run over the next panel)
        colorbar = {"title": {"text": bar, "side": "right"}, "x": sub.xaxis.domain[1] + 0.01, "y": (ydom[0] + ydom[1]) / 2,
                    "len": 0.9 * (ydom[1] - ydom[0]), "thickness": 12}
        value = "%{marker.color:.4g}" if scattered else "%{z:.4g}"
        template = f"{xlabel} %{{x{fx}}}<br>{ylabel} %{{y{fy}}}<br>{bar} {value}"
        text = None if hover is None else np.asarray(hover[k], dtype=object)
        if text is not None:
            template += "<br>%{text}"
        if scattered:
            keep = np.isfinite(z)
            trace = {"type": "scatter", "mode": "markers", "x": _take(xs, keep), "y": _take(ys, keep),
                     "marker": {"color": z[keep], "colorscale": "Viridis", "size": 7, "showscale": True, "colorbar": colorbar},
                     "showlegend": False}
            if text is not None:
                trace["text"] = text[keep].tolist()
        else:
            trace = {"type": "heatmap", "x": xs, "y": ys, "z": z, "colorscale": "Viridis", "hoverongaps": False,
                     "colorbar": colorbar}
            if text is not None:
                trace["text"] = text.tolist()
        fig.add_trace({**trace, "hovertemplate": template + "<extra></extra>"}, row=row, col=col)
        for level in levels:
            fig.add_trace({"type": "contour", "x": xs, "y": ys, "z": z, "showscale": False, "contours": {
                               "coloring": "none", "start": level, "end": level, "size": 1.0, "showlabels": True},
                           "line": {"color": "white", "width": 2}, "hoverinfo": "skip", "name": f"requirement {level:g}",
                           "showlegend": False},
                          row=row, col=col)
        fig.update_xaxes(title_text=xlabel, row=row, col=col, type="log" if log[0] else None)
        fig.update_yaxes(type="log" if log[1] else None, row=row, col=col)
        if col == 1:
            fig.update_yaxes(title_text=ylabel, row=row, col=col)
    fig.update_layout(template="none", title={"text": title, "x": 0.5, "xanchor": "center"}, height=height,
                      margin={"l": 70, "r": 60, "t": 80, "b": 60}, font={"family": "system-ui, sans-serif", "size": 12})
    return fig


def figure_script(fig: go.Figure) -> bytes:
    """The script file of one interactive figure: it hands the figure to the report page's loader."""
    import plotly.io as pio

    return b"adaptarmFigure(document.currentScript, " + pio.to_json(fig, validate=False).encode() + b");\n"


def plotly_js() -> bytes:
    """plotly.js itself (from the installed plotly package; nothing is fetched)."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs().encode()
