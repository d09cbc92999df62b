"""The result of a simulation: every signal, metrics, tables, plots, save and load."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import atomic_write_bytes, atomic_write_text, dumps_strict
from .._validation import FloatArray

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from matplotlib.figure import Figure

    from ..analysis.metrics import Metrics

# The loop's running sums at each recorded sample (sampled mode), in its order: see sampled_loop.loop.
from .loop_data import RECORDED_SUMS, SUM_ROWS

RUNNING_SUMS = SUM_ROWS[:RECORDED_SUMS]  # ("ise", "ist", "ist_applied", "max_abs_error", "error_norm_integral")

# Signals stored per sample, with their column prefix in the trace table.
MATRIX_SIGNALS = ("q", "dq", "qd", "dqd", "e", "r", "tau", "tau_applied", "delta", "phi_hat", "delta_hat", "bound_hits")


class LazyArray:
    """A dataclass field that may be given as a zero-argument callable, called on first read and kept.

    The Lyapunov function along a run costs as much as assembling the rest of the result, and sweeps
    never read it: the simulator hands a function, and ``result.lyapunov`` evaluates it once when asked.
    Given an array (or None), the field is that value.
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = f"_{name}_value"

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return None  # the dataclass's default
        value = obj.__dict__.get(self.slot)
        if callable(value):
            value = value()
            obj.__dict__[self.slot] = value
        return value

    def __set__(self, obj: Any, value: Any) -> None:
        obj.__dict__[self.slot] = value


def _arrow_column(values: np.ndarray) -> Any:
    """``values`` as an Arrow array.  A float64 column is wrapped from its buffer: ``pa.array`` imports
    pandas on its first call (about 0.3 s of a CLI run that never uses it otherwise)."""
    import pyarrow as pa

    if values.dtype == np.float64:
        v = np.ascontiguousarray(values)
        return pa.Array.from_buffers(pa.float64(), v.shape[0], [None, pa.py_buffer(v)])
    return pa.array(values)


@dataclass
class SimulationResult:
    """Signals sampled at ``t`` (controller instants in sampled mode, ``record_dt`` in continuous mode).

    Attributes
    ----------
    t : (N,) time [s]
    q, dq, qd, dqd, e, r : (N, n) joint signals (e = qd - q, r = de + mu e)
    tau : (N, n) commanded torque (held over each sample period in sampled mode)
    tau_applied : (N, n) torque delivered, Lambda(t) tau
    delta : (N, n) true effectiveness deviation delta(t)
    phi_hat : (N, p) parameter estimate (p = 0 for PD/CT)
    delta_hat : (N, n) effectiveness estimate (zeros for controllers that do not estimate it)
    bound_hits : (N, n) 1 where the sampled-data update had to enforce a bound on delta_hat
    states : named controller state groups beyond phi_hat and delta_hat, each (N, k) (BAC:
        ``delta_log_odds``, the log-odds its estimate is integrated in)
    duty : (N, n) the input the actuation held over each sample (the PWM chain: duty after the
        saturation and rate limiter); None for the ideal actuator and in continuous mode
    stage_outputs : what each actuator stage produced at each sample, by the actuation's
        ``output_names``, each (N, n) (PWM chain: ``lambda_tau``, ``duty_command``, ``duty_saturated``)
    stage_flags : per actuator stage (``saturation``, ``rate_limit``) and ``joint_limit``, (N, n):
        1 where it acted
    lyapunov : (N,) Lyapunov function with the true parameters, or None (computed on first read)
    meta : scenario, controller, settings, mode, ...
    """

    t: FloatArray
    q: FloatArray
    dq: FloatArray
    qd: FloatArray
    dqd: FloatArray
    e: FloatArray
    r: FloatArray
    tau: FloatArray
    tau_applied: FloatArray
    delta: FloatArray
    phi_hat: FloatArray
    delta_hat: FloatArray
    bound_hits: FloatArray
    lyapunov: FloatArray | None = LazyArray()  # type: ignore[assignment]
    meta: dict[str, Any] = field(default_factory=dict)
    parameter_names: tuple[str, ...] = ()
    dense: Any = field(default=None, repr=False)  # continuous mode: callable t -> ODE state
    # per actuator stage ("saturation", "rate_limit", "joint_limit"): (N, n), 1 where it acted
    stage_flags: dict[str, FloatArray] = field(default_factory=dict)
    duty: FloatArray | None = None
    states: dict[str, FloatArray] = field(default_factory=dict)
    stage_outputs: dict[str, FloatArray] = field(default_factory=dict)
    # sampled mode: the integrals, peaks and counts the loop accumulated at every sample (exact at any
    # record_every); None for continuous mode and truncated results, whose figures come from the trace
    totals: dict[str, Any] | None = None
    # sampled mode: RUNNING_SUMS at each recorded sample, (N, n) each (error_norm_integral in column 1)
    running: dict[str, FloatArray] = field(default_factory=dict)

    def signals(self) -> dict[str, list[str]]:
        """Every recorded signal and the labels of its columns (as in :meth:`to_pandas`), in order."""
        out: dict[str, list[str]] = {}
        for name in MATRIX_SIGNALS:
            width = getattr(self, name).shape[1]
            out[name] = [f"phi_hat_{self.parameter_names[j]}" if name == "phi_hat" and j < len(self.parameter_names)
                         else f"{name}{j + 1}" for j in range(width)]
        if self.lyapunov is not None:
            out["lyapunov"] = ["V"]
        extra = {"duty": self.duty} if self.duty is not None else {}
        running = {f"running_{k}": v for k, v in self.running.items()}
        for group in (extra, self.states, self.stage_outputs, self.stage_flags, running):
            for name, values in group.items():
                if name in out:
                    raise ValueError(f"signal name {name!r} is recorded twice (a stage output, stage flag or state "
                                     "group named like another signal)")
                out[name] = [f"{name}{j + 1}" for j in range(values.shape[1])]
        labels = [label for cols in out.values() for label in cols]
        if len(set(labels)) != len(labels):
            dup = next(label for label in labels if labels.count(label) > 1)
            raise ValueError(f"column label {dup!r} would be written twice")
        return out

    def stage_fraction(self, stage: str) -> list[float]:
        """Fraction of the run's samples in which ``stage`` acted, per joint (0 where absent)."""
        counts = (self.totals or {}).get("stage_counts", {}).get(stage)  # absent in a truncation
        if counts is not None:
            return [float(v) / self.totals["samples"] for v in counts]  # type: ignore[index]
        flags = self.stage_flags.get(stage)
        if flags is None or flags.size == 0:
            return [0.0] * self.n_joints
        return [float(v) for v in flags.mean(axis=0)]

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def mode(self) -> str:
        return str(self.meta.get("mode", "sampled"))

    @property
    def bound_enforcements(self) -> list[int]:
        """How many samples enforced a bound on delta_hat, per joint."""
        if self.totals is not None and "bound_enforcements" in self.totals:
            return [int(v) for v in self.totals["bound_enforcements"]]
        return [int(v) for v in self.bound_hits.sum(axis=0)]

    @cached_property
    def metrics(self) -> Metrics:
        from ..analysis.metrics import compute_metrics, metrics_from_totals

        return compute_metrics(self) if self.totals is None else metrics_from_totals(self.totals)

    def metrics_over(self, t_start: float) -> Metrics:
        """The metrics over the window ``t >= t_start`` [s] (:func:`~adaptarm.analysis.metrics.window_metrics`)."""
        from ..analysis.metrics import window_metrics

        return window_metrics(self, t_start)

    def window_summary(self) -> dict[str, Any] | None:
        """The metrics' window the run was set up with (``meta["metrics_window"]``: the setting
        ``metrics_from`` and its time), with ``first_sample`` and ``end`` [s] and its ``metrics``; None
        without a window.  A result that ends before its window starts (a truncation) has
        ``metrics = None`` and a ``note`` saying so."""
        window = self.meta.get("metrics_window")
        if not window:
            return None
        from ..analysis.metrics import window_samples
        from ..errors import ParameterError

        start = float(window["start"])
        first = window_samples(self.t, start)
        out = {**window, "first_sample": float(self.t[first]) if first < self.t.shape[0] else None,
               "end": float(self.t[-1])}
        try:
            out["metrics"] = self.metrics_over(start).to_dict()
        except ParameterError as exc:
            out.update(metrics=None, note=exc.message)
        return out

    def estimate_exits(self) -> dict[str, list[float | None]] | None:
        """When the bounded effectiveness estimate first left its bounds ``[delta_min, delta_max]``
        (beyond the slack :func:`~adaptarm.simulation.simulator.result_problems` allows, 1e-4 of the
        interval) and first reached -1, per joint: the first recorded sample's time [s], or None if
        it never did.  None for a controller without bounds on its estimate."""
        settings = self.meta.get("controller_settings") or {}
        if "delta_min" not in settings or "delta_max" not in settings:
            return None
        n = self.delta_hat.shape[1]
        lower = np.broadcast_to(np.asarray(settings["delta_min"], dtype=float), (n,))
        upper = np.broadcast_to(np.asarray(settings["delta_max"], dtype=float), (n,))
        slack = 1e-4 * (upper - lower)
        d = self.delta_hat

        def first(mask: np.ndarray) -> float | None:
            hit = np.flatnonzero(mask)
            return float(self.t[hit[0]]) if hit.size else None

        return {"left_bounds_at": [first((d[:, j] < lower[j] - slack[j]) | (d[:, j] > upper[j] + slack[j]))
                                   for j in range(n)],
                "reached_minus_one_at": [first(d[:, j] <= -1.0) for j in range(n)]}

    def check(self) -> SimulationResult:
        """Raise :class:`~adaptarm.errors.ResultInvalid` if the run's result cannot be trusted
        (``meta["problems"]``: non-finite metrics, an estimate outside its bounds); else return it."""
        from ..errors import ResultInvalid

        problems = self.meta.get("problems")
        if problems:
            raise ResultInvalid("; ".join(problems))
        return self

    def truncate(self, t_end: float) -> SimulationResult:
        """The same run seen only up to ``t_end`` (the simulation is causal).  In sampled mode its
        metrics come from the loop's running sums at the last kept sample, so they are exact at any
        ``record_every``; stage fractions and bound counts then come from the kept trace rows."""
        keep = self.t <= t_end + 1e-9 * max(1.0, abs(t_end))
        arrays = {name: getattr(self, name)[keep] for name in MATRIX_SIGNALS}
        meta = dict(self.meta)
        meta["truncated_at"] = float(t_end)
        running = {k: v[keep] for k, v in self.running.items()}
        totals = None
        if running and keep.any():
            last = int(np.flatnonzero(keep)[-1])
            meta["truncated_at"] = float(self.t[last])  # the last sample kept
            totals = {name: self.running[name][last].tolist() for name in RUNNING_SUMS}
            totals["error_norm_integral"] = float(self.running["error_norm_integral"][last][0])
            totals["duration"] = float(self.t[last] - self.t[0])
            full = self.totals or {}
            if full.get("samples", 0) > 1 and full.get("duration", 0.0) > 0:  # sampled: counts over samples 0..k
                step = full["duration"] / (full["samples"] - 1)
                totals["samples"] = int(round(totals["duration"] / step)) + 1
                totals["stage_counts"] = {k.removeprefix("count_"): v[last].tolist() for k, v in self.running.items()
                                          if k.startswith("count_")}
                if "bound_enforcements" in self.running:
                    totals["bound_enforcements"] = [int(v) for v in self.running["bound_enforcements"][last]]
                elif "bound_enforcements" in full:
                    totals["bound_enforcements"] = [0] * len(full["bound_enforcements"])
        return SimulationResult(
            t=self.t[keep], lyapunov=None if self.lyapunov is None else self.lyapunov[keep], meta=meta,
            parameter_names=self.parameter_names, stage_flags={k: v[keep] for k, v in self.stage_flags.items()},
            duty=None if self.duty is None else self.duty[keep], states={k: v[keep] for k, v in self.states.items()},
            stage_outputs={k: v[keep] for k, v in self.stage_outputs.items()}, totals=totals, running=running, **arrays,
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: meta, metrics, final estimates, bound enforcement counts; for a bounded
        effectiveness estimate, when it first left its bounds and reached -1 (per joint, None: never);
        with a metrics window, ``metrics_window`` (:meth:`window_summary`)."""
        out = dict(self.meta)
        out["metrics"] = self.metrics.to_dict()
        if self.totals is not None:
            out["totals"] = self.totals
        out["final"] = {
            "phi_hat": self.phi_hat[-1].tolist(),
            "delta_hat": self.delta_hat[-1].tolist(),
            "parameter_names": list(self.parameter_names),
        }
        out["bound_enforcements"] = self.bound_enforcements
        exits = self.estimate_exits()
        if exits is not None:  # the printed PAC leaves them within ms; the guard trips seconds later
            out["estimate_left_bounds_at"] = exits["left_bounds_at"]
            out["estimate_reached_minus_one_at"] = exits["reached_minus_one_at"]
        window = self.window_summary()
        if window is not None:
            out["metrics_window"] = window
        out["saturation_fraction"] = self.stage_fraction("saturation")
        out["rate_limit_fraction"] = self.stage_fraction("rate_limit")
        out["joint_limit_fraction"] = self.stage_fraction("joint_limit")
        if any(v > 0 for v in out["joint_limit_fraction"]):
            out["hit_joint_limit"] = True
        return out

    # -- tables -------------------------------------------------------------------------------
    def to_pandas(self) -> pd.DataFrame:
        """One row per sample; columns ``t``, ``q1``, ``q2``, ..., ``phi_hat_<name>``, ``V``."""
        import pandas as pd

        return pd.DataFrame(self._columns())

    def _columns(self) -> dict[str, FloatArray]:
        """The table's columns by label, in order: what :meth:`to_pandas` and :meth:`save` write."""
        cols: dict[str, FloatArray] = {"t": self.t}
        arrays = {name: getattr(self, name) for name in MATRIX_SIGNALS}
        if self.lyapunov is not None:
            arrays["lyapunov"] = self.lyapunov[:, None]
        if self.duty is not None:
            arrays["duty"] = self.duty
        arrays.update(self.states)
        arrays.update(self.stage_outputs)
        arrays.update(self.stage_flags)
        arrays.update({f"running_{k}": v for k, v in self.running.items()})
        for name, labels in self.signals().items():
            for j, label in enumerate(labels):
                cols[label] = arrays[name][:, j]
        return cols

    # -- persistence --------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        """Write ``trace.parquet`` and ``summary.json`` into ``directory`` (atomically)."""
        import io

        import pyarrow as pa
        import pyarrow.parquet as pq

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        cols = self._columns()
        table = pa.Table.from_arrays([_arrow_column(v) for v in cols.values()], names=list(cols))
        meta = {
            "n_joints": self.n_joints, "n_phi": self.phi_hat.shape[1], "n_delta": self.delta_hat.shape[1],
            "parameter_names": list(self.parameter_names), "meta": self.meta,
            "stages": list(self.stage_flags), "states": {k: int(v.shape[1]) for k, v in self.states.items()},
            "stage_outputs": list(self.stage_outputs), "totals": self.totals,
            "running": {k: int(v.shape[1]) for k, v in self.running.items()},
        }
        table = table.replace_schema_metadata({b"adaptarm": dumps_strict(meta).encode()})
        buf = io.BytesIO()
        pq.write_table(table, buf, compression="zstd")
        blob = buf.getvalue()
        summary = self.summary()
        summary["trace_sha256"] = hashlib.sha256(blob).hexdigest()  # what a resumed study checks the trace against
        atomic_write_bytes(d / "trace.parquet", blob)
        atomic_write_text(d / "summary.json", dumps_strict(summary, indent=2) + "\n")
        return d

    @classmethod
    def load(cls, directory: str | Path) -> SimulationResult:
        """Read a result written by :meth:`save`."""
        import pyarrow.parquet as pq

        table = pq.read_table(Path(directory) / "trace.parquet")
        info = json.loads(table.schema.metadata[b"adaptarm"])
        df = table.to_pandas()
        names = tuple(info["parameter_names"])
        sizes = {name: info["n_joints"] for name in MATRIX_SIGNALS}
        sizes["phi_hat"] = info["n_phi"]
        sizes["delta_hat"] = info["n_delta"]
        sizes["bound_hits"] = info["n_delta"]
        arrays: dict[str, FloatArray] = {}
        for name in MATRIX_SIGNALS:
            labels = [
                f"phi_hat_{names[j]}" if name == "phi_hat" and j < len(names) else f"{name}{j + 1}"
                for j in range(sizes[name])
            ]
            arrays[name] = df[labels].to_numpy(dtype=float).reshape(len(df), sizes[name])
        stages = {
            stage: df[[f"{stage}{j + 1}" for j in range(info["n_joints"])]].to_numpy(dtype=float)
            for stage in info.get("stages", [])
        }
        outputs = {
            name: df[[f"{name}{j + 1}" for j in range(info["n_joints"])]].to_numpy(dtype=float)
            for name in info.get("stage_outputs", [])
        }
        duty_cols = [f"duty{j + 1}" for j in range(info["n_joints"])]
        duty = df[duty_cols].to_numpy(dtype=float) if all(c in df for c in duty_cols) else None
        states = {
            group: df[[f"{group}{j + 1}" for j in range(width)]].to_numpy(dtype=float)
            for group, width in info.get("states", {}).items()
        }
        widths = info.get("running", {})
        widths = widths if isinstance(widths, dict) else {name: info["n_joints"] for name in widths}
        running = {
            name: df[[f"running_{name}{j + 1}" for j in range(width)]].to_numpy(dtype=float).reshape(len(df), width)
            for name, width in widths.items()
        }
        return cls(
            running=running, t=df["t"].to_numpy(dtype=float), lyapunov=df["V"].to_numpy(dtype=float) if "V" in df else None,
            meta=info["meta"], parameter_names=names, stage_flags=stages, duty=duty, states=states,
            stage_outputs=outputs, totals=info.get("totals"), **arrays,
        )

    # -- figures ------------------------------------------------------------------------------
    def plot(self, kind: str = "overview") -> Figure:
        """Figure of the run; ``kind`` is ``overview``, ``tracking``, ``torque`` or ``estimates``."""
        from ..analysis.plots import plot_result

        return plot_result(self, kind=kind)
