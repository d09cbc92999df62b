"""The run log, written while the arm moves, and its loading as a :class:`SimulationResult`.

``DIR/log.arrow`` is an Arrow IPC stream: one record batch per ``log_chunk`` samples, written and
flushed as each chunk fills, so a crash or a pulled cable loses at most the last chunk; a stream cut
in the middle of a batch loads up to its last complete batch.  ``DIR/run.json`` holds the
configuration, the software version, the backend, the column layout and, at the end, the outcome
(completed, tripped with the rule, interrupted, or ``log_failed``: the log could not be written, e.g.
a full disk, with ``log_error`` saying why), the cycle-timing statistics, the samples written and the
size of ``log.arrow``.

Integrity (``log_format`` 2): each record batch carries the CRC-32 of its values (the float64 bytes
of its columns in order) in its custom metadata (:data:`CHECKSUM_KEY`).  Loading checks every
batch, the stream's columns against ``run.json``'s, and, for a closed log, that the samples it
records are all there unless the file is shorter than it was written (a cut copy, which loads up to
its last complete batch); a log left open (a crash) may end in one cut batch, no more.  A batch
that fails is refused (:class:`~adaptarm.errors.ParameterError` naming the file and the batch), or,
with ``damaged="cut"``, the log is read up to the batch before it with a :class:`DamagedLogWarning`.
"""

from __future__ import annotations

import json
import warnings
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .. import __version__
from .._io import atomic_write_text
from ..errors import ParameterError
from ..simulation.result import SimulationResult

# the PWM chain's stage outputs and flags: what a log written before they were named in run.json holds
PWM_OUTPUTS = ("lambda_tau", "duty_command", "duty_saturated")
PWM_FLAGS = ("saturation", "rate_limit")
SCALARS = ("t", "compute_us", "jitter_us", "missed", "supervisor_ok")
LOG_FORMAT = 2  # run.json's "log_format": 2, each record batch carries its checksum
CHECKSUM_KEY = b"adaptarm.crc32"  # a batch's custom metadata: the CRC-32 of its values, 8 hex digits


class LogWriteError(OSError):
    """The log could not be written (a full disk, a lost drive): raised by :meth:`RunLog.flush`; the
    message names the file and the system's reason."""


class DamagedLogWarning(UserWarning):
    """A log was read up to a damaged batch (``read_log_table(..., damaged="cut")``)."""


def batch_checksum(columns: Any) -> int:
    """The CRC-32 of a record batch's values: the float64 bytes of its columns, one after another
    (``columns``: a batch's columns, or a C-contiguous array with one row per column)."""
    crc = 0
    for col in columns:
        values = col if isinstance(col, np.ndarray) else col.to_numpy(zero_copy_only=False)
        crc = zlib.crc32(np.ascontiguousarray(values, dtype=np.float64), crc)
    return crc


def groups_per_joint(outputs: tuple[str, ...] = PWM_OUTPUTS, flags: tuple[str, ...] = PWM_FLAGS) -> tuple[str, ...]:
    """The log's per-joint groups: the actuation's stage outputs and flags by their names."""
    return ("q", "dq", "qd", "dqd", "tau", *outputs, "duty", *flags, "delta", "current", "temperature", "pwm_measured")


GROUPS_PER_JOINT = groups_per_joint()


def columns(n_joints: int, n_state: int, n_bounded: int, outputs: tuple[str, ...] = PWM_OUTPUTS,
            flags: tuple[str, ...] = PWM_FLAGS) -> list[str]:
    cols = list(SCALARS)
    for g in groups_per_joint(outputs, flags):
        cols += [f"{g}{j + 1}" for j in range(n_joints)]
    cols += [f"x{i + 1}" for i in range(n_state)] + [f"bound_hits{i + 1}" for i in range(n_bounded)]
    return cols


class RunLog:
    """Appends samples (a dict of arrays per sample) and flushes every ``chunk`` samples; ``outputs``
    and ``flags`` are the actuation's stage output and flag names (each a group of columns, by name)."""

    def __init__(self, folder: str | Path, info: dict[str, Any], n_joints: int, n_state: int, n_bounded: int,
                 chunk: int, outputs: tuple[str, ...] = PWM_OUTPUTS, flags: tuple[str, ...] = PWM_FLAGS) -> None:
        self.folder = folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.cols = columns(n_joints, n_state, n_bounded, outputs, flags)
        self.index = {c: i for i, c in enumerate(self.cols)}
        # where each appended key goes in a row: a column for a scalar, a slice for a group
        self.slots: dict[str, int | slice] = {c: self.index[c] for c in SCALARS}
        for group, width in [*((g, n_joints) for g in groups_per_joint(outputs, flags)), ("x", n_state),
                             ("bound_hits", n_bounded)]:
            if width:
                start = self.index[f"{group}1"]
                self.slots[group] = slice(start, start + width)
        self.n, self.chunk = n_joints, int(chunk)
        self.buf = np.full((self.chunk, len(self.cols)), np.nan)
        self.rows = 0
        self.total = 0
        self.error: str | None = None  # the first write error (the log ends before it)
        self.info_error: str | None = None  # run.json could not be written at the close
        self._ended = False
        self.info = {**info, "adaptarm_version": __version__, "columns": self.cols, "n_joints": n_joints,
                     "n_state": n_state, "n_bounded": n_bounded, "stage_outputs": list(outputs),
                     "stage_flags": list(flags), "log_format": LOG_FORMAT, "status": "running"}
        atomic_write_text(folder / "run.json", json.dumps(self.info, indent=2) + "\n")
        self.schema = pa.schema([(c, pa.float64()) for c in self.cols])
        self._file = open(folder / "log.arrow", "wb")  # noqa: SIM115 - kept open for the run
        self._writer = pa.ipc.new_stream(self._file, self.schema)
        # an empty first batch: pyarrow initialises its IPC machinery (about 0.2 s) now, not mid-run
        self._write(np.empty((len(self.cols), 0)))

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

    def _write(self, by_column: np.ndarray) -> None:
        """One record batch (``by_column``: one C-contiguous row per column) with its checksum, flushed
        to the file; an OSError is kept in :attr:`error` and raised as a :class:`LogWriteError`."""
        if self.error is not None:  # the stream ends in a batch cut by the failure: nothing more goes after it
            raise LogWriteError(self.error)
        batch = pa.RecordBatch.from_arrays([pa.array(col) for col in by_column], schema=self.schema)
        try:
            self._writer.write_batch(batch, custom_metadata={CHECKSUM_KEY: b"%08x" % batch_checksum(by_column)})
            self._file.flush()
        except OSError as exc:
            self.error = f"cannot write {self.folder / 'log.arrow'}: {exc.strerror or exc}"
            raise LogWriteError(self.error) from exc

    def flush(self) -> None:
        """Write the buffered samples as one batch; a write error raises :class:`LogWriteError` (and
        :attr:`error` says it), the samples before it stay readable."""
        if self.rows == 0:
            return
        self._write(np.ascontiguousarray(self.buf[: self.rows].T))
        self.total += self.rows
        self.rows = 0

    def finish(self) -> None:
        """Write the last samples and end the stream; never raises an OSError (it is kept in :attr:`error`)."""
        if self._ended:
            return
        self._ended = True
        try:
            if self.error is None:
                self.flush()
                self._writer.close()  # the end-of-stream marker
                self._file.flush()
        except OSError as exc:
            if self.error is None:
                self.error = f"cannot write {self.folder / 'log.arrow'}: {exc.strerror or exc}"

    def close(self, outcome: dict[str, Any]) -> None:
        """Finish the stream, close the file and write ``run.json`` with ``outcome``, the samples written,
        the file's size and any write error (``log_error``); never raises an OSError: a ``run.json``
        that cannot be written is said in :attr:`info_error` (the folder's ``run.json`` then says
        ``running``: the folder is incomplete)."""
        self.finish()
        try:
            self._file.close()
        except OSError as exc:  # the failed batch's rest, still buffered, cannot go out either
            if self.error is None:
                self.error = f"cannot write {self.folder / 'log.arrow'}: {exc.strerror or exc}"
        try:
            size = (self.folder / "log.arrow").stat().st_size
        except OSError:
            size = None
        self.info.update(outcome, samples=self.total, log_bytes=size)
        if self.error is not None:
            self.info["log_error"] = self.error
            if self.info.get("status") not in ("log_failed", "stop_failed", "error"):
                self.info["status"] = "log_failed"  # a failure the outcome could not know of (the file's close)
        try:
            atomic_write_text(self.folder / "run.json", json.dumps(self.info, indent=2, default=str) + "\n")
        except OSError as exc:
            self.info_error = f"cannot write {self.folder / 'run.json'}: {exc.strerror or exc}"


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_run_info(info: Any, where: str | Path) -> dict[str, Any]:
    """``run.json``'s content (``where``: the file), checked for what reading the log and rebuilding
    its run take: the column layout (``columns``, ``n_joints``, ``n_state``, ``n_bounded``, the stage
    names) and the configuration (``config``: ``scenario``, ``controller``, ``settings``,
    ``soft_start``, ``engine``, ``log_chunk``).  A missing key or a value of the wrong type is a
    ParameterError ``LOG`` naming the file and the key."""
    def bad(key: str, problem: str) -> ParameterError:
        return ParameterError("LOG", f"{where}: {key} {problem}")

    if not isinstance(info, dict):
        raise ParameterError("LOG", f"{where} is not a JSON object (a hardware log's run.json)")
    for key in ("columns", "n_joints", "n_state", "n_bounded", "config"):
        if key not in info:
            raise bad(key, "is missing (the log cannot be read without it)")
    cols = info["columns"]
    if not isinstance(cols, list) or not cols or not all(isinstance(c, str) and c for c in cols):
        raise bad("columns", "must be a list of column names")
    if len(set(cols)) != len(cols):
        raise bad("columns", "names a column twice")
    for key, most in (("n_joints", 1000), ("n_state", 1_000_000), ("n_bounded", 1_000_000)):
        if not _is_count(info[key]) or info[key] > most or (key == "n_joints" and info[key] < 1):
            raise bad(key, f"must be a whole number in {int(key == 'n_joints')}..{most}, got {_shown(info[key])}")
    names = {}
    for key, default in (("stage_outputs", PWM_OUTPUTS), ("stage_flags", PWM_FLAGS)):
        value = info.get(key, list(default))
        if not isinstance(value, list) or not all(isinstance(v, str) and v.isidentifier() for v in value):
            raise bad(key, f"must be a list of stage names, got {_shown(value)}")
        names[key] = tuple(value)
    expected = columns(info["n_joints"], info["n_state"], info["n_bounded"], names["stage_outputs"],
                       names["stage_flags"])
    missing = [c for c in expected if c not in set(cols)]
    if missing:
        raise bad("columns", f"lacks {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}, which a log of "
                             f"n_joints = {info['n_joints']}, n_state = {info['n_state']}, n_bounded = "
                             f"{info['n_bounded']} has")
    cfg = info["config"]
    if not isinstance(cfg, dict):
        raise bad("config", "must be a table (the run's configuration)")
    for key in ("scenario", "controller"):
        if not isinstance(cfg.get(key), str):
            raise bad(f"config.{key}", "is missing or not a string" if key not in cfg else
                      f"must be a string, got {_shown(cfg[key])}")
    if cfg.get("settings") is not None and not isinstance(cfg["settings"], dict):
        raise bad("config.settings", f"must be a table of settings, got {_shown(cfg['settings'])}")
    from .config import MAX_SOFT_START

    ramp = cfg.get("soft_start", 0.0)
    if isinstance(ramp, bool) or not isinstance(ramp, int | float) or not 0 <= ramp <= MAX_SOFT_START:
        raise bad("config.soft_start", f"must be a number of seconds in 0..{MAX_SOFT_START:g}, got {_shown(ramp)}")
    if not isinstance(cfg.get("engine", "auto"), str):
        raise bad("config.engine", f"must be a string, got {_shown(cfg['engine'])}")
    if "log_chunk" in cfg and (not _is_count(cfg["log_chunk"]) or cfg["log_chunk"] < 1):
        raise bad("config.log_chunk", f"must be a whole number >= 1, got {_shown(cfg['log_chunk'])}")
    for key in ("samples", "log_bytes", "log_format"):  # samples, log_bytes: null where not known
        if key in info and not _is_count(info[key]) and not (info[key] is None and key != "log_format"):
            raise bad(key, f"must be a whole number >= 0, got {_shown(info[key])}")
    return info


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class _BatchBytes:
    """The bytes of one record batch of ``rows`` samples with its checksum, as :class:`RunLog` writes
    it: a fixed message for 0 samples, and for more one that grows by 8 bytes per column and sample
    (float64 values, no validity bitmaps, 8-byte padding); ``schema``: the bytes of the stream's
    schema message."""

    def __init__(self, schema: Any) -> None:
        def stream(n: int | None) -> int:
            sink = pa.BufferOutputStream()
            with pa.ipc.new_stream(sink, schema) as w:
                if n is not None:
                    w.write_batch(pa.RecordBatch.from_arrays([pa.array(np.zeros(n))] * len(schema), schema=schema),
                                  custom_metadata={CHECKSUM_KEY: b"0" * 8})
            return int(sink.getvalue().size)

        bare = stream(None)
        self.schema = bare - 8  # less the end-of-stream marker
        self.empty, self.one, self.per_row = stream(0) - bare, stream(1) - bare, 8 * len(schema)

    def __call__(self, rows: int) -> int:
        return self.empty if rows == 0 else self.one + self.per_row * (rows - 1)


_READ_ERRORS = (pa.ArrowException, OSError, ValueError, MemoryError, IndexError, KeyError, OverflowError)


def read_log_table(folder: str | Path, *, damaged: str = "refuse") -> tuple[dict[str, Any], Any]:
    """``run.json`` (checked: :func:`check_run_info`) and the log's complete, verified batches as one
    table (a cut last batch is left out, ``info["truncated"]``).

    ``damaged``: what a damaged ``log.arrow`` (a batch whose checksum fails, an unreadable batch
    where the file goes on, columns other than ``run.json``'s, samples missing from a closed log
    whose file has its full size) does: ``"refuse"`` raises a ParameterError ``LOG`` naming the file
    and the batch; ``"cut"`` reads the batches before it, with a :class:`DamagedLogWarning`
    (``info["damaged"]`` says what).  A log written before checksums (no ``log_format``) is read
    as it is."""
    if damaged not in ("refuse", "cut"):
        raise ParameterError("damaged", f"must be 'refuse' or 'cut', got {damaged!r}")
    d = Path(folder)
    if (d / "run.json").exists() and not (d / "run.json").is_file():
        raise ParameterError("LOG", f"{d / 'run.json'} is not a regular file")
    try:
        info = json.loads((d / "run.json").read_bytes())
    except (OSError, ValueError, RecursionError) as exc:
        why = "nested too deep" if isinstance(exc, RecursionError) else str(exc)[:200]
        raise ParameterError("LOG", f"{d / 'run.json'} cannot be read: {why}") from None
    info = check_run_info(info, d / "run.json")
    path = d / "log.arrow"
    checked = info.get("log_format", 1) >= LOG_FORMAT
    batches: list[Any] = []
    rows, end = 0, 0
    problem: str | None = None  # why the reading stopped before the stream's end
    bad_batch = False
    if path.exists() and not path.is_file():  # a FIFO or a device would block or never end
        raise ParameterError("LOG", f"{path} is not a regular file")
    try:
        size = path.stat().st_size
        f = pa.OSFile(str(path), "rb")
    except OSError as exc:
        raise ParameterError("LOG", f"{path} cannot be read: {exc.strerror or exc}") from None
    with f:
        try:
            reader = pa.ipc.open_stream(f)
            end = f.tell()
        except _READ_ERRORS as exc:
            raise ParameterError("LOG", f"{path} holds no complete chunk: {str(exc)[:200]}") from None
        try:
            same = ([field.name for field in reader.schema] == info["columns"]
                    and all(field.type == pa.float64() for field in reader.schema))
        except ValueError:  # a name that is not UTF-8
            same = False
        if not same:
            raise ParameterError("LOG", f"{path}: its columns are not the ones {d / 'run.json'} lists: the file is "
                                        "damaged or from another run")
        schema = pa.schema([(c, pa.float64()) for c in info["columns"]])  # the stream's, less its flags and metadata
        batch_bytes = _BatchBytes(schema)
        if checked and end != batch_bytes.schema:  # a length that skipped bytes: nothing after it is in step
            problem = f"its schema message spans {end} bytes, not the {batch_bytes.schema} it was written in"
            bad_batch = True
        while not bad_batch:
            try:
                batch, meta = reader.read_next_batch_with_custom_metadata()
                batch.validate(full=True)
            except StopIteration:
                end = f.tell()  # past the end-of-stream marker
                break
            except _READ_ERRORS as exc:  # a batch cut at the file's end, or a damaged one: told apart below
                problem = f"batch {len(batches)} (from sample {rows}) cannot be read ({str(exc)[:120]})"
                break
            if checked:
                stored = (meta or {}).get(CHECKSUM_KEY)
                where = f"batch {len(batches)} (samples {rows}..{rows + batch.num_rows - 1})"
                if stored is None:
                    problem = f"{where} has no checksum"
                elif stored != b"%08x" % batch_checksum(batch.columns):
                    problem = f"{where} fails its checksum"
                elif f.tell() - end != batch_bytes(batch.num_rows):  # a length that skipped or re-read bytes
                    problem = (f"{where} spans {f.tell() - end} bytes, not the {batch_bytes(batch.num_rows)} it "
                               "was written in")
                if problem is not None:
                    bad_batch = True
                    break
            batches.append(batch)
            rows += batch.num_rows
            end = f.tell()
    damage = None
    if checked:
        closed = info.get("samples") is not None and info.get("log_bytes") is not None
        if bad_batch:
            damage = problem
        elif closed and rows < info["samples"]:
            if size >= info["log_bytes"]:  # the file has all it was written with: not a cut copy
                damage = problem or f"the stream ends at sample {rows} of the {info['samples']} it was written with"
            else:
                info["truncated"] = True
        elif not closed and size > end:  # a log left open (a crash) may end in one cut batch
            chunk = (info.get("config") or {}).get("log_chunk")
            if isinstance(chunk, int) and size - end >= batch_bytes(chunk):
                damage = (problem or f"the stream ends at sample {rows}") + (f", and {size - end} bytes follow: "
                                                                            "the file is damaged, not cut")
            else:
                info["truncated"] = True
    elif problem is not None:
        info["truncated"] = True
    if damage is not None:
        if damaged == "refuse":
            raise ParameterError("LOG", f"{path} is damaged: {damage}; the {rows} samples before it can be read with "
                                        f"adaptarm.hardware.log.read_log_table(DIR, damaged='cut')")
        info["damaged"] = damage
        warnings.warn(f"{path} is damaged: {damage}; read the {rows} samples before it", DamagedLogWarning,
                      stacklevel=2)
    return info, pa.Table.from_batches([pa.RecordBatch.from_arrays(b.columns, schema=schema) for b in batches],
                                       schema=schema)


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
        scenario_name, controller_name, stated = cfg["scenario"], cfg["controller"], cfg.get("settings") or {}
    except (KeyError, TypeError) as exc:
        raise ParameterError("LOG", f"{where} lacks the run's configuration ({exc})") from None
    part = "config.scenario"  # what a refusal names: the key of run.json that holds it
    try:
        scenario = get_scenario(scenario_name)
        part = "config.settings"
        settings = scenario.settings(stated)
        part = "config"
        setup = scenario.build(settings, controller_name)
    except ParameterError as exc:
        key = part if part == "config.scenario" else f"{part}.{exc.parameter}"
        raise ParameterError("LOG", f"{where}: {key}: {exc.message}") from None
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
        stage_flags={**{name: group(name) for name in info.get("stage_flags", PWM_FLAGS)},
                     "joint_limit": np.zeros((len(df), n))},
        duty=group("duty"),
        stage_outputs={name: group(name) for name in info.get("stage_outputs", PWM_OUTPUTS)},
    )
    return res
