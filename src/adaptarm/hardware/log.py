"""The run log, written while the arm moves, and its loading as a :class:`SimulationResult`.

``DIR/log.arrow`` is an Arrow IPC stream: one record batch per ``log_chunk`` samples, written and
flushed as each chunk fills, so a crash or a pulled cable loses at most the last chunk; a stream cut
in the middle of a batch loads up to its last complete batch.  ``DIR/run.json`` holds the
configuration, the software version, the backend, the column layout and, at the end, the outcome
(completed, tripped with the rule, or interrupted) and the cycle-timing statistics.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .. import __version__
from .._io import atomic_write_text
from ..errors import ParameterError
from ..simulation.result import SimulationResult

GROUPS_PER_JOINT = ("q", "dq", "qd", "dqd", "tau", "lambda_tau", "duty_command", "duty_saturated", "duty",
                    "saturation", "rate_limit", "delta", "current", "temperature", "pwm_measured")
SCALARS = ("t", "compute_us", "jitter_us", "missed", "supervisor_ok")


def columns(n_joints: int, n_state: int, n_bounded: int) -> list[str]:
    cols = list(SCALARS)
    for g in GROUPS_PER_JOINT:
        cols += [f"{g}{j + 1}" for j in range(n_joints)]
    cols += [f"x{i + 1}" for i in range(n_state)] + [f"bound_hits{i + 1}" for i in range(n_bounded)]
    return cols


class RunLog:
    """Appends samples (a dict of arrays per sample) and flushes every ``chunk`` samples."""

    def __init__(self, folder: str | Path, info: dict[str, Any], n_joints: int, n_state: int, n_bounded: int,
                 chunk: int) -> None:
        self.folder = folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.cols = columns(n_joints, n_state, n_bounded)
        self.index = {c: i for i, c in enumerate(self.cols)}
        # where each appended key goes in a row: a column for a scalar, a slice for a group
        self.slots: dict[str, int | slice] = {c: self.index[c] for c in SCALARS}
        for group, width in [*((g, n_joints) for g in GROUPS_PER_JOINT), ("x", n_state), ("bound_hits", n_bounded)]:
            if width:
                start = self.index[f"{group}1"]
                self.slots[group] = slice(start, start + width)
        self.n, self.chunk = n_joints, int(chunk)
        self.buf = np.full((self.chunk, len(self.cols)), np.nan)
        self.rows = 0
        self.total = 0
        self.info = {**info, "adaptarm_version": __version__, "columns": self.cols, "n_joints": n_joints,
                     "n_state": n_state, "n_bounded": n_bounded, "status": "running"}
        atomic_write_text(folder / "run.json", json.dumps(self.info, indent=2) + "\n")
        self.schema = pa.schema([(c, pa.float64()) for c in self.cols])
        self._file = open(folder / "log.arrow", "wb")  # noqa: SIM115 - kept open for the run
        self._writer = pa.ipc.new_stream(self._file, self.schema)
        # an empty first batch: pyarrow initialises its IPC machinery (about 0.2 s) now, not mid-run
        self._writer.write_batch(pa.RecordBatch.from_arrays([pa.array([], pa.float64())] * len(self.cols),
                                                            schema=self.schema))
        self._file.flush()

    def append(self, values: dict[str, Any]) -> None:
        row = self.buf[self.rows]
        row[:] = np.nan
        slots = self.slots
        for key, value in values.items():
            slot = slots.get(key)
            if slot is not None:  # an empty group (no bounded estimates) has no slot
                row[slot] = value
        self.rows += 1
        if self.rows == self.chunk:
            self.flush()

    def flush(self) -> None:
        if self.rows == 0:
            return
        arrays = [pa.array(self.buf[: self.rows, i]) for i in range(len(self.cols))]
        self._writer.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self.schema))
        self._file.flush()
        self.total += self.rows
        self.rows = 0

    def close(self, outcome: dict[str, Any]) -> None:
        try:
            self.flush()
            self._writer.close()
        finally:
            self._file.close()
            self.info.update(outcome, samples=self.total)
            atomic_write_text(self.folder / "run.json", json.dumps(self.info, indent=2, default=str) + "\n")


def read_log_table(folder: str | Path) -> tuple[dict[str, Any], Any]:
    """``run.json`` and the log's complete batches as one table (a cut last batch is left out)."""
    d = Path(folder)
    try:
        info = json.loads((d / "run.json").read_text())
    except (OSError, ValueError) as exc:
        raise ParameterError("DIR", f"{d / 'run.json'} cannot be read: {exc}") from None
    batches = []
    try:
        with pa.OSFile(str(d / "log.arrow"), "rb") as f:
            reader = pa.ipc.open_stream(f)
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
                except (pa.ArrowInvalid, OSError):  # cut in the middle of a batch
                    info["truncated"] = True
                    break
    except (pa.ArrowInvalid, OSError) as exc:
        if not batches:
            raise ParameterError("DIR", f"{d / 'log.arrow'} holds no complete chunk: {exc}") from None
    schema = pa.schema([(c, pa.float64()) for c in info["columns"]])
    return info, pa.Table.from_batches(batches, schema=schema)


def load_log(folder: str | Path) -> SimulationResult:
    """A run log as a :class:`SimulationResult` (metrics, plots and reports work on it).

    ``tau_applied`` is the torque the measured currents imply (``Kt i``, ``i`` the joint's total current); ``lyapunov`` is left
    out (it needs the true plant).  ``meta`` holds the configuration, the outcome and the timing.
    """
    info, table = read_log_table(folder)
    return result_from_table(table.to_pandas(), info, where=Path(folder) / "run.json")


def result_from_table(df: Any, info: dict[str, Any], *, where: str | Path = "run.json",
                      controller: Any = None) -> SimulationResult:
    """A :class:`SimulationResult` from a table with the run log's columns (:func:`columns`) and the
    log's ``run.json`` content (``config``: scenario, controller, settings; ``n_joints``, ``n_state``,
    ``n_bounded``): the one reading of a log, native or imported (:mod:`adaptarm.logs`).  ``controller``:
    the law that ran, where it is not the configuration's (a replay's playback of a torque)."""
    from ..actuators.chain import PWMActuation
    from ..scenarios import get_scenario

    n, ns, nb = info["n_joints"], info["n_state"], info["n_bounded"]

    def group(name: str, width: int = n) -> np.ndarray:
        return df[[f"{name}{j + 1}" for j in range(width)]].to_numpy(dtype=float).reshape(len(df), width)

    # only what rebuilds the run's objects (a log from another adaptarm version may hold other keys)
    try:
        cfg = info["config"]
        scenario = get_scenario(cfg["scenario"])
        setup = scenario.build(scenario.settings(cfg.get("settings") or {}), cfg["controller"])
    except (KeyError, TypeError) as exc:
        raise ParameterError("DIR", f"{where} lacks the run's configuration ({exc})") from None
    ctrl = setup.controller if controller is None else controller
    x = group("x", ns)
    q, dq, qd, dqd = group("q"), group("dq"), group("qd"), group("dqd")
    e = qd - q
    act = setup.effectiveness
    applied = group("current")  # every backend reports a joint's total current (all its servos)
    if isinstance(act, PWMActuation):
        applied = applied * act.motor.kt
    res = SimulationResult(
        t=df["t"].to_numpy(float), q=q, dq=dq, qd=qd, dqd=dqd, e=e, r=ctrl.filtered_error(e, dqd - dq),
        tau=group("tau"), tau_applied=applied, delta=group("delta"), phi_hat=ctrl.phi_hat(x),
        delta_hat=ctrl.delta_hat(x), bound_hits=group("bound_hits", nb) if nb else np.zeros((len(df), n)),
        lyapunov=None, meta={**info, "mode": "hardware", "model": setup.model.name, "controller": ctrl.name},
        parameter_names=setup.model.parameter_names if ctrl.n_phi else (), states=ctrl.state_signals(x),
        stage_flags={"saturation": group("saturation"), "rate_limit": group("rate_limit"),
                     "joint_limit": np.zeros((len(df), n))},
        duty=group("duty"),
        stage_outputs={name: group(name) for name in ("lambda_tau", "duty_command", "duty_saturated")},
    )
    return res
