"""Figures of a simulation result (matplotlib, headless-safe)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.result import SimulationResult

KINDS = ("overview", "tracking", "torque", "estimates")


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).reshape(rows, cols)
    return fig, axes


def _tracking(ax: Axes, res: SimulationResult, j: int) -> None:
    ax.plot(res.t, np.degrees(res.qd[:, j]), "k--", lw=1.2, label=f"$q_{{d{j + 1}}}$")
    ax.plot(res.t, np.degrees(res.q[:, j]), lw=1.2, label=f"$q_{j + 1}$")
    ax.set_ylabel(f"joint {j + 1} [deg]")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)


def plot_result(res: SimulationResult, kind: str = "overview") -> Figure:
    """Draw ``kind`` (one of ``overview``, ``tracking``, ``torque``, ``estimates``) for a result."""
    if kind not in KINDS:
        raise ParameterError("kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    n = res.n_joints
    title = f"{res.meta.get('scenario', '')} {res.meta.get('controller', '').upper()}".strip()
    if kind == "tracking":
        fig, axes = _figure(n, 2, (10, 2.6 * n))
        for j in range(n):
            _tracking(axes[j, 0], res, j)
            axes[j, 1].plot(res.t, np.degrees(res.e[:, j]), lw=1.0)
            axes[j, 1].set_ylabel(f"$e_{j + 1}$ [deg]")
            axes[j, 1].grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
    elif kind == "torque":
        fig, axes = _figure(n, 1, (8, 2.4 * n))
        for j in range(n):
            ax = axes[j, 0]
            ax.plot(res.t, res.tau[:, j], lw=1.0, label=r"commanded $\tau$")
            ax.plot(res.t, res.tau_applied[:, j], lw=1.0, alpha=0.8, label=r"delivered $\Lambda\tau$")
            ax.set_ylabel(rf"$\tau_{j + 1}$ [N m]")
            ax.legend(loc="upper right", fontsize=8)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("t [s]")
    elif kind == "estimates":
        fig, axes = _figure(2, 1, (8, 5.5))
        ax = axes[0, 0]
        for k in range(res.phi_hat.shape[1]):
            label = res.parameter_names[k] if k < len(res.parameter_names) else f"phi{k + 1}"
            ax.plot(res.t, res.phi_hat[:, k], lw=1.0, label=rf"$\hat\phi$ {label}")
        ax.set_ylabel(r"$\hat\phi$")
        ax.grid(alpha=0.3)
        if res.phi_hat.shape[1]:
            ax.legend(loc="upper right", fontsize=8, ncol=3)
        ax = axes[1, 0]
        for j in range(n):
            line = ax.plot(res.t, res.delta_hat[:, j], lw=1.2, label=rf"$\hat\delta_{j + 1}$")[0]
            ax.plot(res.t, res.delta[:, j], "--", color=line.get_color(), lw=0.8, label=rf"$\delta_{j + 1}$")
        settings = res.meta.get("controller_settings", {})
        for key in ("delta_min", "delta_max"):
            for v in set(settings.get(key, []) or []):
                ax.axhline(v, color="grey", lw=0.6, ls=":")
        ax.set_ylabel(r"$\hat\delta$")
        ax.set_xlabel("t [s]")
        ax.legend(loc="upper right", fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
    else:
        fig, axes = _figure(2, 2, (11, 6))
        for j in range(n):
            axes[0, 0].plot(res.t, np.degrees(res.e[:, j]), lw=1.0, label=f"$e_{j + 1}$")
            axes[0, 1].plot(res.t, res.tau[:, j], lw=1.0, label=rf"$\tau_{j + 1}$")
            axes[1, 1].plot(res.t, res.delta_hat[:, j], lw=1.0, label=rf"$\hat\delta_{j + 1}$")
        _tracking(axes[1, 0], res, 0)
        axes[0, 0].set_ylabel("error [deg]")
        axes[0, 1].set_ylabel("commanded torque [N m]")
        axes[1, 1].set_ylabel(r"$\hat\delta$")
        for ax in axes.flat:
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
    fig.suptitle(title)
    return fig
