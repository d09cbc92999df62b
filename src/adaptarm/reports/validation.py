"""Validation report: a log beside its closed- and open-loop replays in simulation (:mod:`adaptarm.logs.replay`).

``DIR/validate.md`` and ``.html`` hold the metric table (the thesis's rows: integrals of e^2 and tau^2
per joint, RMS and peak error) for the log and both replays, the difference statistics per joint, and
overlaid traces (``validate.png``); ``validate.json`` the same numbers.

The difference statistics compare a replay's signal ``y_sim`` with the log's ``y``: RMS and peak of
``y_sim - y``, and the fit ``100 (1 - ||y_sim - y|| / ||y - mean(y)||)`` % (MATLAB ``compare``'s
normalised root-mean-square fit: 100 is exact, 0 no better than the mean, negative worse).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import atomic_write_text, dumps_strict
from ..errors import ParameterError, SimulationDiverged
from ..logs.replay import ReplayBasis, replay, replay_basis
from ..simulation.result import SimulationResult
from .render import save_figure, table_md, write_report

SIGNALS = (("q", "angle", "deg"), ("tau", "commanded torque", "N m"), ("tau_applied", "delivered torque", "N m"))


def fit_percent(y: np.ndarray, y_sim: np.ndarray) -> float:
    """``100 (1 - ||y_sim - y|| / ||y - mean(y)||)``; NaN where ``y`` is constant or not finite.

    Examples
    --------
    >>> fit_percent(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0]))
    100.0
    >>> round(fit_percent(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 1.0])), 6)
    0.0
    """
    spread = float(np.linalg.norm(y - np.mean(y)))
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(y_sim))) or spread == 0.0:
        return float("nan")
    return 100.0 * (1.0 - float(np.linalg.norm(y_sim - y)) / spread)


def difference_statistics(log: SimulationResult, sim: SimulationResult) -> list[dict[str, Any]]:
    """Per signal and joint: RMS and peak difference, and the fit (module docstring)."""
    rows = []
    k = min(log.t.shape[0], sim.t.shape[0])
    for name, label, unit in SIGNALS:
        a, b = getattr(log, name)[:k], getattr(sim, name)[:k]
        scale = 180.0 / np.pi if unit == "deg" else 1.0
        for j in range(log.n_joints):
            y, y_sim = a[:, j] * scale, b[:, j] * scale
            finite = bool(np.all(np.isfinite(y)) and np.all(np.isfinite(y_sim)))
            d = y_sim - y
            rows.append({"signal": f"{label} {j + 1} [{unit}]", "rms_difference": float(np.sqrt(np.mean(d * d))) if finite else np.nan,
                         "peak_difference": float(np.max(np.abs(d))) if finite else np.nan, "fit_percent": fit_percent(y, y_sim)})
    return rows


def metric_row(label: str, res: SimulationResult) -> dict[str, Any]:
    m = res.metrics
    row: dict[str, Any] = {"run": label}
    for j in range(res.n_joints):
        row[f"int e{j + 1}^2 [rad^2 s]"] = m.ise[j]
    for j in range(res.n_joints):
        row[f"int tau{j + 1}^2 [N^2 m^2 s]"] = m.ist[j]
    row["RMS error [deg]"] = float(np.sqrt(np.mean(np.square(m.rms_error_deg))))
    row["max error [deg]"] = float(np.max(m.max_error_deg))
    return row


@dataclass
class Validation:
    """A log, its replays (None where one diverged, with the reason in ``failures``) and the statistics."""

    log: SimulationResult
    basis: ReplayBasis
    closed: SimulationResult | None
    open: SimulationResult | None
    failures: dict[str, str] = field(default_factory=dict)

    def metrics(self) -> pd.DataFrame:
        rows = [metric_row("log", self.log)]
        for label, res in (("closed-loop replay", self.closed), ("open-loop replay", self.open)):
            if res is not None:
                rows.append(metric_row(label, res))
        return pd.DataFrame(rows)

    def differences(self) -> dict[str, list[dict[str, Any]]]:
        return {mode: difference_statistics(self.log, res) for mode, res in (("closed", self.closed), ("open", self.open))
                if res is not None}

    def gaps(self) -> dict[str, Any] | None:
        """The log's skipped cycles and what the replays did about them (None: it has none)."""
        grid, handling = self.basis.grid, self.basis.gap_handling()
        if grid is None or handling is None:
            return None
        return {"skipped_cycles": grid.skipped, "gaps": grid.gaps, "period": grid.period, "handling": handling}

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.basis.scenario.name, "controller": self.basis.controller,
                "reference": self.basis.reference_kind, "settings": self.basis.settings.model_dump(mode="json"),
                "gaps": self.gaps(),
                "metrics": self.metrics().to_dict(orient="records"), "differences": self.differences(),
                "failures": self.failures, "engines": {m: r.meta.get("engine") for m, r in (("closed", self.closed),
                                                                                           ("open", self.open)) if r}}


def validate_log(log: SimulationResult, *, against: str | None = None, overrides: dict[str, Any] | None = None) -> Validation:
    """Replay ``log`` closed- and open-loop on ``against`` (default: the log's scenario and settings, with
    ``overrides``) and gather the statistics.  A replay that diverges is reported, not raised."""
    basis = replay_basis(log, against, overrides)
    out: dict[str, SimulationResult | None] = {}
    failures: dict[str, str] = {}
    for mode in ("closed", "open"):
        try:
            sim = replay(log, basis, mode)
        except (SimulationDiverged, ParameterError) as exc:  # the other replay may still run
            out[mode], failures[mode] = None, str(exc)
            continue
        if sim.t.shape != log.t.shape or not np.allclose(sim.t, log.t, rtol=0, atol=1e-9 * max(1.0, float(log.t[-1]))):
            out[mode], failures[mode] = None, "its time grid differs from the log's (not compared)"
            continue
        out[mode] = sim
    if not any(out.values()):
        raise ParameterError("LOG", "neither replay ran: " + "; ".join(f"{m}: {r}" for m, r in failures.items()))
    return Validation(log, basis, out["closed"], out["open"], failures)


def plot_validation(v: Validation):  # type: ignore[no-untyped-def]
    import matplotlib.pyplot as plt

    n = v.log.n_joints
    fig, axes = plt.subplots(4, n, figsize=(5.5 * n, 10), sharex=True, squeeze=False)
    runs = [("log", v.log, "k", "-"), ("closed loop", v.closed, "C0", "--"), ("open loop", v.open, "C3", ":")]
    for j in range(n):
        for label, res, color, style in runs:
            if res is None:
                continue
            axes[0, j].plot(res.t, np.degrees(res.q[:, j]), color=color, ls=style, label=label)
            axes[1, j].plot(res.t, np.degrees(res.e[:, j]), color=color, ls=style, label=label)
            axes[2, j].plot(res.t, res.tau[:, j], color=color, ls=style, label=label)
            if np.all(np.isfinite(res.tau_applied[:, j])):
                axes[3, j].plot(res.t, res.tau_applied[:, j], color=color, ls=style, label=label)
        axes[0, j].plot(v.log.t, np.degrees(v.log.qd[:, j]), color="0.6", lw=0.8, label="reference")
        axes[0, j].set_title(f"joint {j + 1}")
        axes[3, j].set_xlabel("t [s]")
    for i, label in enumerate(("q [deg]", "e [deg]", "tau commanded [N m]", "tau delivered [N m]")):
        axes[i, 0].set_ylabel(label)
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def validation_markdown(v: Validation, name: str, figure: str | None) -> str:
    s = v.basis
    lines = [f"# Validation: {name} against `{s.scenario.name}` / {s.controller.upper()}", "",
             f"The log ({v.log.t.shape[0]} samples, {v.log.t[-1]:g} s) beside two simulations of it on "
             f"`{s.scenario.name}` (fidelity `{getattr(s.settings, 'fidelity', '-')}`, "
             f"{getattr(s.settings, 'rate_hz', float('nan')):g} Hz):", "",
             "- **closed-loop replay**: the same controller, settings and reference "
             f"({s.reference_kind}) from the log's first state: the simulation's prediction of the whole run;",
             "- **open-loop replay**: the log's commanded torque, sample by sample, through the simulated actuator "
             "chain into the simulated plant: the plant model's error alone, without the controller's correction "
             "(it accumulates: open-loop drift is expected to grow with time).", ""]
    handling = s.gap_handling()
    if handling:
        lines += [f"Skipped cycles: {handling[0].upper()}{handling[1:]}.", ""]
    for mode, reason in v.failures.items():
        lines += [f"The {mode}-loop replay did not run: {reason}.", ""]
    lines += ["## Metrics", "", table_md(v.metrics()), "", "## Differences from the log", ""]
    for mode, rows in v.differences().items():
        lines += [f"{mode.capitalize()}-loop replay:", "", table_md(pd.DataFrame(rows)), ""]
    lines += ["Fit: 100 (1 - ||y_sim - y|| / ||y - mean(y)||) %, as MATLAB's `compare` (100 exact, 0 no better than "
              "the log's mean).", ""]
    if "open" in v.differences():
        timing = ("" if handling else  # a replay on the sim backend reads its current as the log does
                  ", and for a hardware log by a sample's timing too: the log's is Kt times the current read at the "
                  "start of a cycle, before that cycle's duty goes out; the simulation's is the torque of the cycle's "
                  "own duty")
        lines += ["In the open-loop replay the commanded torque is the log's by construction; its delivered torque "
                  f"differs where the simulated chain does (back-EMF at another speed, saturation){timing}.", ""]
    if figure:
        lines += ["## Traces", "", f"![log and replays]({figure})", ""]
    return "\n".join(lines) + "\n"


def write_validation(v: Validation, folder: str | Path, name: str, *, figures: bool = True) -> dict[str, Path]:
    """Write ``validate.md``, ``validate.html``, ``validate.json`` (and ``validate.png``) into ``folder``."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    figure = None
    if figures:
        import matplotlib.pyplot as plt

        fig = plot_validation(v)
        save_figure(fig, d / "validate.png")
        plt.close(fig)
        figure = "validate.png"
    md = validation_markdown(v, name, figure)
    write_report(md, d / "validate.md", d / "validate.html", f"Validation: {name}")
    atomic_write_text(d / "validate.json", dumps_strict(v.to_dict(), indent=2) + "\n")
    return {"markdown": d / "validate.md", "html": d / "validate.html", "json": d / "validate.json"}
