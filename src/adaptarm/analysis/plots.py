"""Figures of a simulation result (matplotlib, headless-safe).

Legends sit above their panel, outside the axes (:func:`legend_off_data`), so that no curve is hidden
behind one whatever the run does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.legend import Legend

    from ..simulation.result import SimulationResult

KINDS = ("overview", "tracking", "torque", "estimates")


def legend_off_data(ax: Axes, handles: list[Any] | None = None, labels: list[str] | None = None, fontsize: float = 8) -> Legend:
    """A legend above ``ax``, outside its axes (never over the data), one row of up to six entries.

    Parameters
    ----------
    ax : Axes
        The panel.
    handles, labels : list, optional
        The entries (default: the panel's labelled artists).
    fontsize : float
        Font size [pt].

    Returns
    -------
    matplotlib.legend.Legend
    """
    if handles is None or labels is None:
        handles, labels = ax.get_legend_handles_labels()
    # constrained layout makes room for a legend outside its axes: the panels below move down
    return ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=max(1, min(len(handles), 6)),
                     fontsize=fontsize, frameon=False, borderaxespad=0.2, handlelength=2.0, columnspacing=1.4)


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).reshape(rows, cols)
    return fig, axes


def estimates_delta(res: SimulationResult) -> bool:
    """Whether the run's controller estimates the effectiveness (BAC, PAC; not SAC, PD, CT).

    Parameters
    ----------
    res : SimulationResult
        A run; its ``meta["controller_settings"]`` (or, failing that, ``meta["controller"]``) decides.

    Returns
    -------
    bool
    """
    settings = res.meta.get("controller_settings") or {}
    if settings:
        return "delta_hat0" in settings
    return str(res.meta.get("controller", "")).lower() in ("bac", "pac")


def unit_label(unit: str) -> str:
    """An axis-label unit suffix, `` [kg m$^2$]``, or ``""`` for an unknown unit."""
    return f" [{unit.replace('^2', '$^2$')}]" if unit else ""


def parameter_groups(res: SimulationResult) -> list[tuple[str, list[int]]]:
    """Indices of ``phi_hat`` grouped by unit, in order of first appearance.

    Parameters
    ----------
    res : SimulationResult
        A run; its units come from ``meta["parameter_units"]`` (one per parameter).

    Returns
    -------
    list of (unit, indices)
        One group per unit; a single group with unit ``""`` when the units are unknown (older runs,
        models without units).
    """
    p = res.phi_hat.shape[1]
    units = list(res.meta.get("parameter_units") or [])
    if len(units) != p:
        return [("", list(range(p)))] if p else []
    groups: dict[str, list[int]] = {}
    for k, unit in enumerate(units):
        groups.setdefault(unit, []).append(k)
    return list(groups.items())


def plot_parameter_group(ax: Axes, res: SimulationResult, unit: str, indices: list[int]) -> None:
    """Draw the estimates ``phi_hat[:, indices]`` (solid) and their true values (dotted) on ``ax``."""
    true = res.meta.get("true_parameters") or {}
    for k in indices:
        name = res.parameter_names[k] if k < len(res.parameter_names) else f"phi{k + 1}"
        line = ax.plot(res.t, res.phi_hat[:, k], lw=1.0, label=rf"$\hat\phi$ {name}")[0]
        if name in true:
            ax.axhline(true[name], color=line.get_color(), lw=0.7, ls=":")
    ax.set_ylabel(r"$\hat\phi$" + unit_label(unit) + ("\n(dotted: true)" if true else ""))
    ax.grid(alpha=0.3)
    legend_off_data(ax)


def plot_torque_panel(ax: Axes, res: SimulationResult, j: int, name: str | None = None) -> Axes | None:
    """Joint ``j``'s commanded torque ``tau`` and delivered torque ``tau_applied`` on ``ax``, and the
    PWM duty after the limiters (``res.duty``, PWM chain only) on a second y-axis.

    Returns
    -------
    Axes or None
        The duty axis (None for the ideal actuator).
    """
    name = name or f"joint {j + 1}"
    ideal = res.duty is None
    lines = ax.plot(res.t, res.tau[:, j], lw=0.8, label=r"commanded $\tau$")
    lines += ax.plot(res.t, res.tau_applied[:, j], lw=0.8, alpha=0.85,
                     label=r"delivered $\Lambda\tau$" if ideal else "delivered (motor)")
    ax.set_ylabel(f"{name} torque [N m]")
    ax.grid(alpha=0.3)
    twin = None
    if not ideal:
        twin = ax.twinx()
        lines += twin.plot(res.t, res.duty[:, j], "--", lw=0.8, color="tab:green", label="PWM duty (right)")
        twin.set_ylabel("PWM duty [-]")
        # the duty axis spans the saturation band: with the linear torque-to-PWM law an auto-scaled
        # duty axis would draw the duty exactly on top of the commanded torque
        limit = (res.meta.get("actuation") or {}).get("pwm_limit")
        if limit:
            twin.set_ylim(-1.05 * limit, 1.05 * limit)
            for v in (-limit, limit):
                twin.axhline(v, color="tab:green", lw=0.5, ls=":")
    legend_off_data(ax, lines, [ln.get_label() for ln in lines])
    return twin


def _tracking(ax: Axes, res: SimulationResult, j: int) -> None:
    ax.plot(res.t, np.degrees(res.qd[:, j]), "k--", lw=1.2, label=f"$q_{{d{j + 1}}}$")
    ax.plot(res.t, np.degrees(res.q[:, j]), lw=1.2, label=f"$q_{j + 1}$")
    ax.set_ylabel(f"joint {j + 1} [deg]")
    legend_off_data(ax)
    ax.grid(alpha=0.3)


def plot_result(res: SimulationResult, kind: str = "overview") -> Figure:
    """Draw ``kind`` (one of ``overview``, ``tracking``, ``torque``, ``estimates``) for a result."""
    if kind not in KINDS:
        raise ParameterError("kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    n = res.n_joints
    title = f"{res.meta.get('scenario', '')} {res.meta.get('controller', '').upper()}".strip()
    if kind == "tracking":
        fig, axes = _figure(n, 2, (12, 2.9 * n))
        for j in range(n):
            _tracking(axes[j, 0], res, j)
            axes[j, 1].plot(res.t, np.degrees(res.e[:, j]), lw=1.0)
            axes[j, 1].set_ylabel(f"$e_{j + 1}$ [deg]")
            axes[j, 1].grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
    elif kind == "torque":
        fig, axes = _figure(n, 1, (12, 2.7 * n))
        for j in range(n):
            plot_torque_panel(axes[j, 0], res, j, f"joint {j + 1}")
        axes[-1, 0].set_xlabel("t [s]")
    elif kind == "estimates":
        groups = parameter_groups(res)
        with_delta = estimates_delta(res)
        rows = max(1, len(groups) + int(with_delta))
        fig, axes = _figure(rows, 1, (12, 2.9 * rows))
        for row, (unit, indices) in enumerate(groups):
            plot_parameter_group(axes[row, 0], res, unit, indices)
        if with_delta:
            ax = axes[-1, 0]
            for j in range(n):
                line = ax.plot(res.t, res.delta_hat[:, j], lw=1.2, label=rf"$\hat\delta_{j + 1}$")[0]
                ax.plot(res.t, res.delta[:, j], "--", color=line.get_color(), lw=0.8, label=rf"$\delta_{j + 1}$")
            settings = res.meta.get("controller_settings", {})
            for key in ("delta_min", "delta_max"):
                for v in set(settings.get(key, []) or []):
                    ax.axhline(v, color="grey", lw=0.6, ls=":")
            ax.set_ylabel(r"$\hat\delta$")
            legend_off_data(ax)
            ax.grid(alpha=0.3)
        if not groups and not with_delta:
            axes[0, 0].text(0.5, 0.5, "this controller estimates nothing", ha="center", va="center",
                            transform=axes[0, 0].transAxes)
        axes[-1, 0].set_xlabel("t [s]")
    else:
        fig, axes = _figure(2, 2, (12, 7))
        for j in range(n):
            axes[0, 0].plot(res.t, np.degrees(res.e[:, j]), lw=1.0, label=f"$e_{j + 1}$")
            axes[0, 1].plot(res.t, res.tau[:, j], lw=1.0, label=rf"$\tau_{j + 1}$")
        _tracking(axes[1, 0], res, 0)
        if estimates_delta(res):
            for j in range(n):
                axes[1, 1].plot(res.t, res.delta_hat[:, j], lw=1.0, label=rf"$\hat\delta_{j + 1}$")
            axes[1, 1].set_ylabel(r"$\hat\delta$")
        else:  # no effectiveness estimate to show: the second joint's tracking instead
            _tracking(axes[1, 1], res, min(1, n - 1))
        axes[0, 0].set_ylabel("error [deg]")
        axes[0, 1].set_ylabel("commanded torque [N m]")
        for ax in axes.flat:
            ax.grid(alpha=0.3)
            legend_off_data(ax)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
    fig.suptitle(title)
    return fig
