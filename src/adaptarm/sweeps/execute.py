"""Running a sweep: chunks of runs on a local process pool or a Dask cluster, written as they finish.

The output folder holds ``sweep.json`` (the spec, its hash and its input files' content hashes),
``chunks/chunk-NNNNNN.parquet`` (one file per finished chunk, written atomically) and, at the end,
``runs.parquet`` (all rows in run order, streamed chunk by chunk so memory stays flat).  A sweep
restarted with the same spec and folder computes only the chunks that are missing; a different spec
in a used folder is refused, and so is the same spec on an edited input file (its ``urdf:`` file):
the spec's identity holds the files' content, not their paths, so a moved checkout resumes.  Every
row depends only on the spec and its run index (:mod:`.spec`), so the table is the same whichever
executor ran it and however it was interrupted.

Each chunk records in its schema metadata the spec hash and adaptarm version that computed it, the
runs it holds (``start stop``) and a checksum of its content; a chunk that fails any of these (damaged,
edited, copied over another, stale) is recomputed with a :class:`ChunkWarning`, and the assembly of
``runs.parquet`` checks every chunk again, so that every run appears exactly once.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import math
import os
import shlex
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from functools import lru_cache
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .._io import atomic_write_bytes, atomic_write_text, loads_json_text, not_regular_file, read_regular_bytes
from ..errors import GainConditionWarning, ParameterError, SimulationDiverged
from .spec import Expansion, PlannedRun, SweepSpec, spec_hash, spec_inputs

METRICS_PER_JOINT = ("ise", "ist", "ist_applied", "rms_error_deg", "max_error_deg")
METRICS_SCALAR = ("average_error_deg", "rms_norm_error_deg")
FRACTIONS = ("saturation_fraction", "rate_limit_fraction", "joint_limit_fraction")


# -- rows ------------------------------------------------------------------------------------------


def replay_command(scenario: str, planned: PlannedRun) -> str:
    """The ``adaptarm run`` command that reproduces one row (values as exact JSON)."""
    parts = ["adaptarm", "run", scenario, "--controller", planned.controller]
    for key in sorted(planned.overrides):
        value = json.dumps(planned.overrides[key], separators=(",", ":"))
        parts += ["--set", f"{key}={value}"]
    return " ".join(shlex.quote(p) for p in parts)


def columns(exp: Expansion) -> dict[str, str]:
    """The table's columns and their types, fixed by the spec (so every chunk has the same schema)."""
    cols: dict[str, str] = {"run": "int64", "point": "int64", "draw": "int64", "controller": "string"}
    def numeric(values: list[Any]) -> bool:
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)

    kinds = {key: numeric(g.points()) for (key, _, _), g in zip(exp.keys, exp.spec.grid, strict=False)}
    kinds.update({key: numeric([p[key] for p in exp.spec.points]) for key in exp.point_keys})
    for key in exp.varied_columns():
        cols[key] = "float64" if kinds.get(key, True) else "string"
    cols.update({"diverged": "bool", "diverged_time": "float64", "diverged_signal": "string", "error": "string"})
    n = exp.n_joints
    for name in METRICS_PER_JOINT:
        cols.update({f"{name}{j + 1}": "float64" for j in range(n)})
    cols.update({name: "float64" for name in METRICS_SCALAR})
    for name in ("bound_enforcements", *FRACTIONS, "delta_hat_final"):
        cols.update({f"{name}{j + 1}": "float64" for j in range(n)})
    if has_window(exp):  # the metrics over the window t >= metrics_from, and where it started
        cols["window_start"] = "float64"
        for name in METRICS_PER_JOINT:
            cols.update({f"window_{name}{j + 1}": "float64" for j in range(n)})
        cols.update({f"window_{name}": "float64" for name in METRICS_SCALAR})
    cols.update({"engine": "string", "wall_time_s": "float64", "command": "string"})
    return cols


def has_window(exp: Expansion) -> bool:
    """Whether the sweep's runs have a metrics window (``metrics_from`` set, varied or a point's)."""
    return (getattr(exp.base, "metrics_from", None) is not None or "metrics_from" in exp.point_keys
            or any(name == "metrics_from" for _, name, _ in exp.keys))


def _row(exp: Expansion, planned: PlannedRun, out: Path | None) -> dict[str, Any]:
    row: dict[str, Any] = {"run": planned.index, "point": planned.point, "draw": planned.draw,
                           "controller": planned.controller, "diverged": False, "diverged_time": math.nan,
                           "diverged_signal": "", "error": "", "engine": "", "wall_time_s": math.nan,
                           "command": replay_command(exp.scenario.name, planned)}
    for key, value in planned.varied.items():
        row[key] = value if isinstance(value, (int, float)) and not isinstance(value, bool) else json.dumps(value)
    started = time.perf_counter()
    try:
        # checked before any work (run_sweep: Expansion.check_all), so not built with every controller again
        settings = exp.scenario.settings(planned.overrides, check=not exp.checked(planned.index))
        with warnings.catch_warnings():  # reported once for the whole sweep (Expansion.check_all)
            warnings.simplefilter("ignore", GainConditionWarning)
            result = exp.scenario.run(settings, planned.controller, **_no_rerun(type(exp.scenario)))
    except SimulationDiverged as exc:
        row.update(diverged=True, diverged_time=exc.time, diverged_signal=exc.signal,
                   wall_time_s=time.perf_counter() - started)
        return row
    except ParameterError as exc:  # a point the spec reached beyond the checked ones
        row.update(error=str(exc), wall_time_s=time.perf_counter() - started)
        return row
    summary = result.summary()
    metrics = summary["metrics"]
    for name in METRICS_PER_JOINT:
        row.update({f"{name}{j + 1}": float(v) for j, v in enumerate(metrics[name])})
    row.update({name: float(metrics[name]) for name in METRICS_SCALAR})
    row.update({f"bound_enforcements{j + 1}": float(v) for j, v in enumerate(summary["bound_enforcements"])})
    for name in FRACTIONS:
        row.update({f"{name}{j + 1}": float(v) for j, v in enumerate(summary[name])})
    row.update({f"delta_hat_final{j + 1}": float(v) for j, v in enumerate(result.delta_hat[-1])})
    window = summary.get("metrics_window")
    if window is not None and window.get("metrics") is not None:
        row["window_start"] = float(window["start"])
        for name in METRICS_PER_JOINT:
            row.update({f"window_{name}{j + 1}": float(v) for j, v in enumerate(window["metrics"][name])})
        row.update({f"window_{name}": float(window["metrics"][name]) for name in METRICS_SCALAR})
    row.update(engine=str(result.meta.get("engine")), wall_time_s=float(result.meta.get("wall_time_s", math.nan)))
    if out is not None and exp.spec.traces:
        trace = result.to_pandas().iloc[:: exp.spec.trace_decimation]
        buf = io.BytesIO()
        trace.to_parquet(buf, index=False)
        atomic_write_bytes(out / "traces" / f"run-{planned.index:07d}.parquet", buf.getvalue())
    return row


@lru_cache(maxsize=64)
def _no_rerun(kind: type) -> dict[str, bool]:
    """``trace_divergence=False`` for a scenario whose ``run`` takes it (a sweep does not pay a second run per
    divergence to say when an estimate left its bounds); nothing for a plugin's own ``run(settings, controller)``."""
    import inspect

    return {"trace_divergence": False} if "trace_divergence" in inspect.signature(kind.run).parameters else {}


def frame(exp: Expansion, rows: list[dict[str, Any]]) -> pd.DataFrame:
    cols = columns(exp)
    df = pd.DataFrame(rows).reindex(columns=list(cols))
    for name, kind in cols.items():
        df[name] = df[name].astype(kind)
    return df


@lru_cache(maxsize=4)
def _expansion(spec_json: str) -> Expansion:
    return Expansion(SweepSpec.model_validate_json(spec_json))


class ChunkWarning(UserWarning):
    """A chunk file could not be reused (damaged, edited, copied over another, stale) and is recomputed."""


def chunk_tag(spec: SweepSpec, inputs: dict[str, dict[str, str]] | None = None) -> bytes:
    """What a chunk file is stamped with: the spec's hash (its input files' content included) and the
    adaptarm version that computed it."""
    from .. import __version__

    return f"{spec_hash(spec, inputs)} {__version__}".encode()


def table_sha256(table: pa.Table) -> str:
    """A checksum of a table's content (column names, types, values and nulls; not its metadata), the
    same for the table a chunk was made from and the one read back from its file."""
    import numpy as np
    import pyarrow.compute as pc

    digest = hashlib.sha256()
    for field, column in zip(table.schema, table.columns, strict=True):
        arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
        digest.update(f"{field.name}\0{field.type}\0{len(arr)}\0".encode())
        digest.update(np.asarray(arr.is_null().to_numpy(zero_copy_only=False), dtype=bool).tobytes())
        kind = field.type
        if pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_boolean(kind):
            filled = pc.fill_null(arr, pa.scalar(False if pa.types.is_boolean(kind) else 0, kind)) if arr.null_count else arr
            digest.update(np.ascontiguousarray(filled.to_numpy(zero_copy_only=False)).tobytes())
        else:
            digest.update(json.dumps(arr.to_pylist(), default=str).encode())
    return digest.hexdigest()


def run_chunk(spec_json: str, start: int, stop: int, out: str | None) -> bytes:
    """Run ``start <= index < stop`` of the sweep and return the rows as parquet bytes, stamped with
    :func:`chunk_tag`, the run range and the content's checksum (the task of every executor; module
    level so that process pools and Dask can ship it)."""
    exp = _expansion(spec_json)
    folder = Path(out) if out is not None else None
    rows = [_row(exp, exp.run(i), folder) for i in range(start, stop)]
    table = pa.Table.from_pandas(frame(exp, rows), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"adaptarm_chunk": chunk_tag(exp.spec),
                                           b"adaptarm_runs": f"{start} {stop}".encode(),
                                           b"adaptarm_sha256": table_sha256(table).encode()})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


# -- the sweep -------------------------------------------------------------------------------------


def _chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk-{k:06d}.parquet"


def _chunk_problem(path: Path, start: int, stop: int, tag: bytes) -> tuple[str | None, pa.Table | None]:
    """``(None, table)`` if the chunk file at ``path`` holds runs ``start <= run < stop`` of this sweep
    intact; else why not (``"missing"`` when there is no file) and None.  A chunk is reused only if
    it is a readable regular file, was computed for this spec (input files included) by this adaptarm
    version, records the run range its name stands for, holds exactly those runs, and its content
    matches its checksum."""
    if not os.path.lexists(path):
        return "missing", None
    odd = not_regular_file(path)
    if odd is not None:
        return odd, None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is recomputed
        return f"cannot be read ({type(exc).__name__}: {str(exc)[:100]})", None
    meta = table.schema.metadata or {}
    if meta.get(b"adaptarm_chunk") != tag:
        return "was computed for another spec, other input files or another adaptarm version", None
    runs = meta.get(b"adaptarm_runs")
    if runs != f"{start} {stop}".encode():
        if runs is None:
            return "records no run range (written by an older adaptarm)", None
        try:
            a, b = (int(v) for v in runs.split())
            held = f"runs {a}-{b - 1}"
        except ValueError:
            held = "an unreadable run range"
        return f"holds {held}, not runs {start}-{stop - 1} (copied or renamed from another chunk)", None
    if table.num_rows != stop - start or "run" not in table.column_names:
        return f"holds {table.num_rows} rows, not the {stop - start} of its runs", None
    if table.column("run").to_pylist() != list(range(start, stop)):
        return f"does not hold runs {start}-{stop - 1} in order", None
    if meta.get(b"adaptarm_sha256") != table_sha256(table).encode():
        return "does not match its checksum (edited or damaged)", None
    return None, table


SWEEP_JSON_MAX_BYTES = 64 * 1024**2


def read_sweep_json(folder: Path, option: str = "DIR") -> dict[str, Any]:
    """``sweep.json`` of a sweep folder, checked: a regular file of UTF-8 JSON, an object with
    ``spec_hash`` (text), ``spec`` (a valid sweep spec), ``n_runs`` and ``chunk_size`` (whole
    numbers); anything else is a ParameterError naming the file and what is wrong.  Returns the object
    with ``spec`` as a :class:`SweepSpec` and the raw spec under ``spec_json``."""
    from pydantic import ValidationError

    path = folder / "sweep.json"
    try:
        info = loads_json_text(read_regular_bytes(path, SWEEP_JSON_MAX_BYTES))
    except FileNotFoundError:
        raise ParameterError(option, f"{path} does not exist; is {folder} a sweep folder (run 'adaptarm sweep')?") from None
    except OSError as exc:
        raise ParameterError(option, f"{path} cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise ParameterError(option, f"{path} {exc}") from None
    if not isinstance(info, dict):
        raise ParameterError(option, f"{path} is not a JSON object (it is {type(info).__name__})")
    kinds = {"spec_hash": str, "spec": dict, "n_runs": int, "chunk_size": int}
    for key, kind in kinds.items():
        if key not in info:
            raise ParameterError(option, f"{path} has no {key!r}")
        value = info[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ParameterError(option, f"{path}: {key!r} must be {'an integer' if kind is int else kind.__name__}, "
                                         f"got {type(value).__name__}")
    if info["n_runs"] < 0 or info["chunk_size"] < 1:
        raise ParameterError(option, f"{path}: n_runs must be >= 0 and chunk_size >= 1, got {info['n_runs']} and "
                                     f"{info['chunk_size']}")
    try:
        spec = SweepSpec.model_validate(info["spec"])
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or "spec"
        raise ParameterError(option, f"{path}: its spec is not a sweep spec ({where}: {first.get('msg')})") from None
    except RecursionError:
        raise ParameterError(option, f"{path}: its spec is nested too deep to be read") from None
    return {**info, "spec": spec, "spec_json": info["spec"]}


def prepare_folder(out: Path, spec: SweepSpec, exp: Expansion, inputs: dict[str, dict[str, str]] | None = None) -> None:
    """Create (or check) the sweep folder; a folder holding another sweep, the same spec on edited input
    files, or a damaged ``sweep.json`` is refused."""
    from .. import __version__

    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "chunks").mkdir(exist_ok=True)
        probe = out / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ParameterError("--out", f"cannot write to {out}: {exc.strerror or exc}") from None
    inputs = spec_inputs(spec) if inputs is None else inputs
    meta_path = out / "sweep.json"
    digest = spec_hash(spec, inputs)
    if os.path.lexists(meta_path):
        try:
            old = read_sweep_json(out, "--out")
        except ParameterError as exc:
            raise ParameterError("--out", f"{out} holds a sweep whose sweep.json is damaged ({exc.message}); use another "
                                          "folder or remove it") from None
        if old["spec_hash"] != digest:
            before, now = old["spec_json"], spec.model_dump(mode="json")
            changed = sorted(k for k in {*before, *now} if before.get(k) != now.get(k))
            if "scenario" in changed and all(str(v.get("scenario", "")).startswith("urdf:") for v in (before, now)):
                changed.remove("scenario")  # the file moved: what it holds is compared below
            was = old.get("inputs") if isinstance(old.get("inputs"), dict) else {}
            edited = [f"{d['path']} ({role}) changed since the sweep started" for role, d in sorted(inputs.items())
                      if not isinstance(was.get(role), dict) or was[role].get("sha256") != d["sha256"]]
            if changed:
                detail = f"differs in: {', '.join(changed)}"
            elif edited and was:
                detail = "the same spec on other input files: " + "; ".join(edited)
            else:
                detail = "its sweep.json was written by an older adaptarm, without its input files' content"
            raise ParameterError("--out", f"{out} holds another sweep (spec hash {old['spec_hash']!r}, this one "
                                          f"{digest!r}; {detail}); use another folder or remove it")
        return
    try:
        atomic_write_text(meta_path, json.dumps({"spec_hash": digest, "spec": spec.model_dump(mode="json"),
                                                 "inputs": inputs, "n_runs": exp.n_runs, "chunk_size": spec.chunk_size,
                                                 "adaptarm_version": __version__}, indent=2) + "\n")
    except OSError as exc:
        raise _writing(out, "sweep.json", exc, 0, math.ceil(exp.n_runs / spec.chunk_size)) from None


Progress = Callable[[int], None]


def _inline(spec_json: str, chunks: list[tuple[int, int, int]], out: str, workers: int) -> Iterator[tuple[int, bytes]]:
    for k, start, stop in chunks:
        yield k, run_chunk(spec_json, start, stop, out)


def _pool_context() -> Any:
    """Workers forked from a fork server that has imported adaptarm (fast start, no threads inherited);
    spawn where there is no fork server (Windows).  Either way the workers import the caller's main
    module, so a script must call :func:`run_sweep` under ``if __name__ == "__main__":``."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return get_context("spawn")
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["adaptarm.sweeps.execute"])
    return ctx


def _worker_init() -> None:
    """Workers leave Ctrl-C to the parent (which stops them), so a terminal's SIGINT to the whole
    process group prints no worker tracebacks; and they end when the parent dies (:func:`_watch_parent`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _watch_parent()


WATCH_POLL_S = 0.5  # the fallback's polling period, where the parent's death cannot be waited for


def _watch_parent() -> None:
    """End this worker as soon as the process that started it is gone: a SIGKILLed sweep leaves no one
    to stop its workers, and a worker blocked on its task queue, or the fork server holding them, would
    otherwise live on.  A daemon thread waits on the parent's sentinel (a pipe the parent holds open,
    which every start method provides; it reads as ready when the parent ends, however it ends); where
    there is none it polls the parent's pid (Linux: a pidfd)."""
    import multiprocessing

    parent = multiprocessing.parent_process()
    sentinel = getattr(parent, "sentinel", None) if parent is not None else None

    def leave() -> None:
        os._exit(70)  # EX_SOFTWARE: nothing to clean up, the parent writes every file

    if sentinel is not None:
        from multiprocessing.connection import wait as wait_ready

        def watch() -> None:
            wait_ready([sentinel])
            leave()
    else:
        ppid = os.getppid()

        def watch() -> None:
            while True:
                time.sleep(WATCH_POLL_S)
                if os.getppid() != ppid:  # re-parented: the parent is gone
                    leave()

    threading.Thread(target=watch, name="adaptarm-watch-parent", daemon=True).start()


def _processes(spec_json: str, chunks: list[tuple[int, int, int]], out: str, workers: int) -> Iterator[tuple[int, bytes]]:
    from concurrent.futures.process import BrokenProcessPool

    try:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(), initializer=_worker_init)
        try:
            yield from _windowed(lambda c: pool.submit(run_chunk, spec_json, c[1], c[2], out), chunks, 4 * workers, wait)
        except BaseException:  # Ctrl-C, SIGTERM, an error: stop the workers now (finished chunks are on disk)
            workers_now = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers_now:
                proc.terminate()
            raise
        pool.shutdown(wait=True)
    except BrokenProcessPool:
        raise RuntimeError(
            "a sweep worker process died. Called from a script, run_sweep must sit under "
            "'if __name__ == \"__main__\":' (worker processes import the script); otherwise a worker ran out of "
            "memory or crashed (try workers=1 to see its error)") from None


def _windowed(submit: Callable[[Any], Any], chunks: list[tuple[int, int, int]], window: int, wait_fn: Any) -> Iterator[tuple[int, bytes]]:
    """Keep at most ``window`` chunks in flight (memory flat however many chunks)."""
    todo = iter(chunks)
    pending: dict[Any, int] = {}
    for c in todo:
        pending[submit(c)] = c[0]
        if len(pending) >= window:
            break
    while pending:
        done, _ = wait_fn(list(pending), return_when=FIRST_COMPLETED)
        for fut in done:
            k = pending.pop(fut)
            yield k, fut.result()
            nxt = next(todo, None)
            if nxt is not None:
                pending[submit(nxt)] = nxt[0]


DASK_CONNECT_TIMEOUT_S = 10.0  # to reach a scheduler and read its handshake
DASK_HANDSHAKE_MAX_BYTES = 1 << 20  # a scheduler's handshake is about 60 bytes


def _dask_host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``tcp://HOST:PORT`` (or ``HOST:PORT``) address; None for another protocol."""
    rest = address
    if "://" in address:
        scheme, rest = address.split("://", 1)
        if scheme != "tcp":
            return None
    host, sep, port = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ParameterError("--dask", f"must be 'local' or tcp://HOST:PORT with a port in [1, 65535], got {address[:80]!r}")
    return host, int(port)


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Check, within ``timeout`` seconds, that ``address`` answers as a Dask scheduler does: on a new
    connection it sends its handshake first, one small framed message (8-byte total length, frame
    count, frame lengths, msgpack).  Something else (an HTTP reply, a short or oversized frame, a
    closed connection, silence) is a ParameterError naming the address, before the Dask client, which
    would wait without end or try to allocate whatever length the peer sent, ever sees it."""
    import socket
    import struct

    where = _dask_host_port(address)
    if where is None:
        return
    timeout = DASK_CONNECT_TIMEOUT_S if timeout is None else timeout
    deadline = time.monotonic() + timeout
    prefix = f"{address} is not a Dask scheduler that answers ('local' or tcp://host:port)"

    def left() -> float:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError
        return remaining

    try:
        with socket.create_connection(where, timeout=left()) as sock:
            def read(n: int) -> bytes:
                data = b""
                while len(data) < n:
                    sock.settimeout(left())
                    part = sock.recv(n - len(data))
                    if not part:
                        raise ParameterError("--dask", f"{prefix}: it closed the connection after {len(data)} bytes "
                                                       "instead of sending a Dask handshake")
                    data += part
                return data

            head = read(8)
            (total,) = struct.unpack("Q", head)
            if not 16 <= total <= DASK_HANDSHAKE_MAX_BYTES:
                raise ParameterError("--dask", f"{prefix}: it sent {head[:8]!r}, not the start of a Dask handshake")
            body = read(total)
            (count,) = struct.unpack_from("Q", body)
            if not 1 <= count <= 64 or 8 * (1 + count) > total:
                raise ParameterError("--dask", f"{prefix}: its first message is not a Dask message ({count} frames)")
            lengths = struct.unpack_from(f"{count}Q", body, 8)
            if sum(lengths) != total - 8 * (1 + count):
                raise ParameterError("--dask", f"{prefix}: its first message is not a Dask message (frame lengths "
                                               "do not add up)")
    except TimeoutError:
        raise ParameterError("--dask", f"{prefix}: no Dask handshake within {timeout:g} s") from None
    except OSError as exc:
        raise ParameterError("--dask", f"cannot reach a scheduler at {address!r} ('local' or tcp://host:port): "
                                       f"{exc.strerror or exc}") from None


def _dask(address: str, timeout: float | None = None) -> Callable[..., Iterator[tuple[int, bytes]]]:
    timeout = DASK_CONNECT_TIMEOUT_S if timeout is None else timeout

    def run(spec_json: str, chunks: list[tuple[int, int, int]], out: str, workers: int) -> Iterator[tuple[int, bytes]]:
        try:
            from distributed import Client, LocalCluster
            from distributed import wait as dask_wait
        except ImportError:
            raise ParameterError("--dask", "needs the 'distributed' package (pip install 'adaptarm[dask]')") from None
        cluster = None
        if address == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:  # run_sweep has probed it (probe_scheduler): it answers as a scheduler
            try:
                client = Client(address, timeout=f"{timeout}s")
            except Exception as exc:  # noqa: BLE001 - whatever a peer that is not a scheduler makes the client raise
                raise ParameterError("--dask", f"cannot reach a scheduler at {address!r} ('local' or tcp://host:port): "
                                               f"{type(exc).__name__}: {str(exc)[:200]}") from None
        try:
            n = max(1, len(client.scheduler_info().get("workers", {})) or workers)

            def wait_fn(futs: list[Any], return_when: str) -> tuple[Any, Any]:
                done = dask_wait(futs, return_when="FIRST_COMPLETED")
                return done.done, done.not_done

            yield from _windowed(lambda c: client.submit(run_chunk, spec_json, c[1], c[2], out, pure=False),
                                 chunks, 4 * n, wait_fn)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    return run


# -- resources ---------------------------------------------------------------------------------------

WORKER_BASE_BYTES = 256 * 1024**2  # one worker process with numpy, pandas, pyarrow, numba and the engines loaded


def worker_bytes(exp: Expansion) -> int:
    """An estimate of one worker's memory: the process itself and the largest trace one of its runs
    keeps (the simulator's own estimate, for the base settings and each controller)."""
    from ..actuators.chain import Actuation, IdealActuation
    from ..simulation.simulator import estimate_bytes

    largest = 0
    for c in exp.spec.controllers:
        try:
            planned = exp.run(exp.spec.controllers.index(c))
            setup = exp.scenario.build(exp.scenario.settings(planned.overrides), c)
            act = setup.effectiveness if isinstance(setup.effectiveness, Actuation) else IdealActuation(setup.effectiveness)
            largest = max(largest, estimate_bytes(setup.model.n_joints, setup.controller, act, setup.options)[1])
        except Exception:  # noqa: BLE001 - an estimate: a run that cannot be built reports itself later
            continue
    return WORKER_BASE_BYTES + largest


def cap_workers(requested: int, n_chunks: int, exp: Expansion, explicit: bool) -> tuple[int, str | None]:
    """The workers to start: at most ``requested``, one per chunk left to compute, and as many as the
    available memory holds (:func:`worker_bytes`, 80 % of what is available); and a note saying so
    when fewer than asked for (when ``explicit``) or than the cores (when not)."""
    from ..simulation.simulator import available_memory

    n = max(1, min(requested, n_chunks))
    reasons = [f"{n_chunks} chunk{'s' if n_chunks != 1 else ''} to compute"] if n < requested else []
    free = available_memory()
    by_memory = False
    if n > 1 and free is not None:
        per = worker_bytes(exp)
        fit = max(1, int(0.8 * free // per))
        if fit < n:
            n, by_memory = fit, True
            reasons.append(f"about {per / 1024**2:.0f} MiB per worker and {free / 1024**3:.1f} GiB of memory available")
    note = None
    if n < requested and (explicit or by_memory):
        note = f"using {n} worker{'s' if n != 1 else ''}, not {requested}: " + "; ".join(reasons)
    return n, note


def warm_up(exp: Expansion) -> None:
    """Compile (or load) the engine for each controller in this process, so workers load it from the
    disk cache instead of all compiling at once."""
    for c in exp.spec.controllers:
        planned = exp.run(exp.spec.controllers.index(c))
        try:
            settings = exp.scenario.settings(planned.overrides)
            t_short = 2.0 / float(getattr(settings, "rate_hz", 1000.0))
            brief = {**planned.overrides, "t_final": t_short}
            if getattr(settings, "t_fault", None) is not None:  # the same components, the fault inside the brief run
                brief["t_fault"] = min(float(settings.t_fault), t_short)  # type: ignore[attr-defined]
            if "metrics_from" in brief:  # a window does not change what is compiled
                brief["metrics_from"] = None
            short = exp.scenario.settings(brief)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainConditionWarning)
                exp.scenario.run(short, c)
        except (ParameterError, SimulationDiverged):
            pass  # the run itself will report it


def _check_report_keys(exp: Expansion) -> None:
    """``metric`` and ``requirement`` name columns of the table: checked before the work, not after."""
    from .report import metric_column

    empty = pd.DataFrame({name: pd.Series(dtype=kind) for name, kind in columns(exp).items()})
    for key, metric in (("metric", exp.spec.metric), *((f"requirement.{m}", m) for m in exp.spec.requirement)):
        try:
            metric_column(empty, metric)
        except ParameterError as exc:
            raise ParameterError(key, exc.message) from None


def _no_space(exc: OSError) -> bool:
    return exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1), errno.EFBIG) or "No space left" in str(exc)


def _writing(out: Path, what: str, exc: OSError, done: int, total: int) -> ParameterError:
    """The error for a write into the sweep folder that failed (a full disk, a read-only one)."""
    kept = f"{done} of {total} chunks are finished and kept whole; "
    if _no_space(exc):
        return ParameterError("--out", f"no space left on the device of {out} (writing {what}): {kept}free some space "
                                       "(or use another --out) and run the same command again to resume")
    return ParameterError("--out", f"cannot write {what} in {out}: {exc.strerror or exc}; {kept}run the same command "
                                   "again to resume")


def run_sweep(spec: SweepSpec, out: Path, *, workers: int | None = None, dask: str | None = None,
              progress: Callable[[int, int], None] | None = None,
              note: Callable[[str], None] | None = None) -> tuple[Path, dict[str, Any]]:
    """Run (or resume) a sweep into ``out``; returns the path of ``runs.parquet`` and run statistics.

    Workers are capped at the chunks left to compute and at what the memory holds (:func:`cap_workers`);
    ``note`` is told so (default: a ``UserWarning``).  A chunk found
    damaged, swapped or stale is recomputed with a :class:`ChunkWarning`; one that still fails after
    that is a ParameterError naming its file.  A full disk is a ParameterError naming the folder (the
    chunks finished before stay whole, and running again resumes)."""
    exp = Expansion(spec)
    _check_report_keys(exp)
    for message in exp.check_all():
        warnings.warn(message, GainConditionWarning, stacklevel=2)
    if dask and dask != "local":
        probe_scheduler(dask)  # a peer that is not a scheduler: exit 2 now, not after the warm-up
    inputs = spec_inputs(spec)
    prepare_folder(out, spec, exp, inputs)
    size = spec.chunk_size
    n_chunks = math.ceil(exp.n_runs / size)
    ranges = [(k, k * size, min(exp.n_runs, (k + 1) * size)) for k in range(n_chunks)]
    tag = chunk_tag(spec, inputs)
    todo = []
    for c in ranges:
        why, _ = _chunk_problem(_chunk_path(out, c[0]), c[1], c[2], tag)
        if why is not None:
            if why != "missing":
                warnings.warn(f"{_chunk_path(out, c[0]).relative_to(out)}: {why}; recomputing it", ChunkWarning,
                              stacklevel=2)
            todo.append(c)
    requested = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
    n_workers, why_fewer = (requested, None) if (dask and dask != "local") or not todo else \
        cap_workers(requested, len(todo), exp, explicit=workers is not None)
    if why_fewer:
        if note is not None:
            note(why_fewer)
        else:
            warnings.warn(why_fewer, UserWarning, stacklevel=2)
    started = time.perf_counter()
    done_runs = exp.n_runs - sum(c[2] - c[1] for c in todo)
    if progress:
        progress(done_runs, exp.n_runs)
    computed = 0
    executor: Any = _inline
    spec_json = spec.model_dump_json()

    def compute(chunks: list[tuple[int, int, int]]) -> None:
        nonlocal done_runs, computed, executor
        use = max(1, min(n_workers, len(chunks)))
        executor = _dask(dask) if dask else (_processes if use > 1 else _inline)
        sizes = {k: stop - start for k, start, stop in chunks}
        for k, data in executor(spec_json, chunks, str(out), use if not dask else n_workers):
            writing["what"] = str(_chunk_path(out, k).relative_to(out))
            atomic_write_bytes(_chunk_path(out, k), data)
            writing["what"] = "a chunk or a trace"
            done_runs += sizes[k]
            computed += sizes[k]
            if progress:
                progress(done_runs, exp.n_runs)

    table_path = out / "runs.parquet"
    writing = {"what": "a chunk or a trace"}
    try:
        if todo:
            warm_up(exp)
            compute(todo)
        moved = spec.scenario if spec.scenario.startswith("urdf:") else None
        writing["what"] = "runs.parquet"
        bad = _concatenate(out, ranges, table_path, tag, scenario=moved)
        if bad:  # written whole but wrong when read back (changed since, or an input file changed meanwhile)
            for k, why in bad:
                warnings.warn(f"{_chunk_path(out, k).relative_to(out)}: {why}; recomputing it", ChunkWarning,
                              stacklevel=2)
            done_runs -= sum(ranges[k][2] - ranges[k][1] for k, _ in bad)
            compute([ranges[k] for k, _ in bad])
            writing["what"] = "runs.parquet"
            bad = _concatenate(out, ranges, table_path, tag, scenario=moved)
            if bad:
                k, why = bad[0]
                raise ParameterError("--out", f"{_chunk_path(out, k)} {why} even after recomputing it (did an input "
                                              "file change during the sweep?); remove the folder and run again")
    except OSError as exc:
        if not (_no_space(exc) or exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM)):
            raise
        finished = sum(1 for c in ranges if _chunk_path(out, c[0]).exists())
        raise _writing(out, writing["what"], exc, finished, n_chunks) from None
    stats = {"runs": exp.n_runs, "computed": computed, "chunks": n_chunks,
             "wall_s": time.perf_counter() - started, "workers": n_workers, "executor": f"dask {dask}" if dask else
             ("processes" if executor is _processes else "inline")}
    return table_path, stats


CHUNK_ONLY_METADATA = (b"adaptarm_runs", b"adaptarm_sha256")  # one chunk's own: not the whole table's


def _replay_from(table: pa.Table, scenario: str) -> pa.Table:
    """``table`` with every replay command naming ``scenario``: the rows of a ``urdf:`` sweep computed
    before its checkout moved name the file where it was then."""
    import pyarrow.compute as pc

    i = table.column_names.index("command")
    head = f"adaptarm run {shlex.quote(scenario)} --controller ".replace("\\", "\\\\")
    fixed = pc.replace_substring_regex(table.column(i), r"^adaptarm run ('[^']*'|[^ ']+) --controller ", head)
    return table.set_column(i, table.schema.field(i), fixed.cast(table.schema.field(i).type))


def _concatenate(out: Path, ranges: list[tuple[int, int, int]], target: Path, tag: bytes,
                 group_rows: int = 65_536, scenario: str | None = None) -> list[tuple[int, str]]:
    """Stream the chunks into ``runs.parquet`` (written to a temporary file, then renamed), in row
    groups of about ``group_rows`` rows (one per chunk would make the footer grow with the sweep),
    checking each chunk as it is read (:func:`_chunk_problem`: its runs, its checksum), so that every
    run appears exactly once.  Returns the chunks that failed, ``[(k, why)]``, and then writes nothing.
    With ``scenario`` (a ``urdf:`` sweep), every replay command names it as it is now."""
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    writer = None
    pending: list[Any] = []
    rows = 0
    bad: list[tuple[int, str]] = []

    def flush() -> None:
        nonlocal rows
        if pending:
            writer.write_table(pa.concat_tables(pending))  # type: ignore[union-attr]
            pending.clear()
            rows = 0

    try:
        for k, start, stop in ranges:
            why, table = _chunk_problem(_chunk_path(out, k), start, stop, tag)
            if why is not None or table is None:
                bad.append((k, why or "cannot be read"))
                continue
            if bad:
                continue  # the table will not be written: only look for the other bad chunks
            if scenario is not None:
                table = _replay_from(table, scenario)
            if writer is None:
                meta = {k2: v for k2, v in (table.schema.metadata or {}).items() if k2 not in CHUNK_ONLY_METADATA}
                writer = pq.ParquetWriter(tmp, table.schema.with_metadata(meta))
            pending.append(table.cast(writer.schema))
            rows += table.num_rows
            if rows >= group_rows:
                flush()
        if writer is not None and not bad:
            flush()
            writer.close()
            writer = None
            os.replace(tmp, target)
    finally:
        if writer is not None:
            writer.close()
        tmp.unlink(missing_ok=True)
    return bad


RUNS_COLUMNS = {"run": "i", "point": "i", "draw": "i", "controller": "OSU", "diverged": "b", "diverged_time": "f",
                "diverged_signal": "OSU", "error": "OSU", "command": "OSU"}  # dtype kinds a report relies on


def load_runs(folder: str | Path) -> pd.DataFrame:
    """The sweep table of ``folder`` (``runs.parquet``); a file that is missing, not a regular file,
    not a parquet table, or without the columns every sweep table has is a ParameterError naming it."""
    path = Path(folder) / "runs.parquet"
    if not os.path.lexists(path):
        raise ParameterError("DIR", f"{path} does not exist (run 'adaptarm sweep' first)")
    odd = not_regular_file(path)
    if odd is not None:
        raise ParameterError("DIR", f"{path} {odd}")
    try:
        df = pq.read_table(path).to_pandas()
    except Exception as exc:  # noqa: BLE001 - truncated, garbage, another format: say so, naming the file
        raise ParameterError("DIR", f"{path} cannot be read as a sweep table ({type(exc).__name__}: "
                                    f"{str(exc)[:160]}); run 'adaptarm sweep' again to rebuild it") from None
    families = (*METRICS_PER_JOINT, "bound_enforcements", *FRACTIONS, "delta_hat_final")
    n = max([int(c[len(f):]) for c in map(str, df.columns) for f in families
             if c.startswith(f) and c[len(f):].isdigit() and len(c) - len(f) < 5] or [1])  # the arm's joints
    per_joint = [f"{name}{j}" for name in families for j in range(1, n + 1)]
    missing = [c for c in [*RUNS_COLUMNS, *per_joint, *METRICS_SCALAR] if c not in df.columns]
    if missing:
        listed = ", ".join(map(repr, missing[:5])) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        raise ParameterError("DIR", f"{path} is not a sweep table: it has no column {listed}; run 'adaptarm sweep' "
                                    "again to rebuild it")
    for name, kinds in {**RUNS_COLUMNS, **dict.fromkeys([*per_joint, *METRICS_SCALAR], "f")}.items():
        kind = df[name].dtype.kind
        if kind not in kinds and not (kinds == "OSU" and isinstance(df[name].dtype, pd.StringDtype)):
            raise ParameterError("DIR", f"{path}: column {name!r} has type {df[name].dtype}, not the sweep table's")
    return df


__all__ = ["ChunkWarning", "cap_workers", "columns", "load_runs", "probe_scheduler", "read_sweep_json", "replay_command",
           "run_chunk", "run_sweep", "table_sha256"]
