"""Running a sweep: chunks of runs on a local process pool or a Dask cluster, written as they finish.

The output folder holds ``sweep.json`` (the spec and its hash), ``chunks/chunk-NNNNNN.parquet`` (one
file per finished chunk, written atomically) and, at the end, ``runs.parquet`` (all rows in run order,
streamed chunk by chunk so memory stays flat).  A sweep restarted with the same spec and folder
computes only the chunks that are missing; a different spec in a used folder is refused.  Every row
depends only on the spec and its run index (:mod:`.spec`), so the table is the same whichever executor
ran it and however it was interrupted.
"""

from __future__ import annotations

import io
import json
import math
import os
import shlex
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

from .._io import atomic_write_bytes, atomic_write_text
from ..errors import GainConditionWarning, ParameterError, SimulationDiverged
from .spec import Expansion, PlannedRun, SweepSpec, spec_hash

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
    cols.update({"engine": "string", "wall_time_s": "float64", "command": "string"})
    return cols


def _row(exp: Expansion, planned: PlannedRun, out: Path | None) -> dict[str, Any]:
    row: dict[str, Any] = {"run": planned.index, "point": planned.point, "draw": planned.draw,
                           "controller": planned.controller, "diverged": False, "diverged_time": math.nan,
                           "diverged_signal": "", "error": "", "engine": "", "wall_time_s": math.nan,
                           "command": replay_command(exp.scenario.name, planned)}
    for key, value in planned.varied.items():
        row[key] = value if isinstance(value, (int, float)) and not isinstance(value, bool) else json.dumps(value)
    started = time.perf_counter()
    try:
        settings = exp.scenario.settings(planned.overrides)
        with warnings.catch_warnings():  # reported once for the whole sweep (Expansion.check_all)
            warnings.simplefilter("ignore", GainConditionWarning)
            result = exp.scenario.run(settings, planned.controller)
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
    row.update(engine=str(result.meta.get("engine")), wall_time_s=float(result.meta.get("wall_time_s", math.nan)))
    if out is not None and exp.spec.traces:
        trace = result.to_pandas().iloc[:: exp.spec.trace_decimation]
        buf = io.BytesIO()
        trace.to_parquet(buf, index=False)
        atomic_write_bytes(out / "traces" / f"run-{planned.index:07d}.parquet", buf.getvalue())
    return row


def frame(exp: Expansion, rows: list[dict[str, Any]]) -> pd.DataFrame:
    cols = columns(exp)
    df = pd.DataFrame(rows).reindex(columns=list(cols))
    for name, kind in cols.items():
        df[name] = df[name].astype(kind)
    return df


@lru_cache(maxsize=4)
def _expansion(spec_json: str) -> Expansion:
    return Expansion(SweepSpec.model_validate_json(spec_json))


def chunk_tag(spec: SweepSpec) -> bytes:
    """What a chunk file is stamped with: the spec's hash and the adaptarm version that computed it."""
    from .. import __version__

    return f"{spec_hash(spec)} {__version__}".encode()


def run_chunk(spec_json: str, start: int, stop: int, out: str | None) -> bytes:
    """Run ``start <= index < stop`` of the sweep and return the rows as parquet bytes, stamped with
    :func:`chunk_tag` (the task of every executor; module level so that process pools and Dask can
    ship it)."""
    exp = _expansion(spec_json)
    folder = Path(out) if out is not None else None
    rows = [_row(exp, exp.run(i), folder) for i in range(start, stop)]
    table = pa.Table.from_pandas(frame(exp, rows), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"adaptarm_chunk": chunk_tag(exp.spec)})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    return buf.getvalue()


# -- the sweep -------------------------------------------------------------------------------------


def _chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk-{k:06d}.parquet"


def _chunk_ok(path: Path, expected: int, tag: bytes) -> bool:
    """A chunk is reused only if it is readable, complete, and was computed for this spec by this
    adaptarm version (anything else is recomputed)."""
    if not path.exists():
        return False
    try:
        meta = pq.ParquetFile(path)
        return meta.metadata.num_rows == expected and (meta.schema_arrow.metadata or {}).get(b"adaptarm_chunk") == tag
    except Exception:  # noqa: BLE001 - any unreadable file is recomputed
        return False


def prepare_folder(out: Path, spec: SweepSpec, exp: Expansion) -> None:
    """Create (or check) the sweep folder; a folder holding another sweep is refused."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "chunks").mkdir(exist_ok=True)
        probe = out / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ParameterError("--out", f"cannot write to {out}: {exc.strerror or exc}") from None
    meta_path = out / "sweep.json"
    digest = spec_hash(spec)
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("spec_hash") != digest:
            if not old:
                detail = "its sweep.json is damaged"
            else:
                before, now = old.get("spec", {}), spec.model_dump(mode="json")
                changed = sorted(k for k in {*before, *now} if before.get(k) != now.get(k))
                detail = f"spec hash {old.get('spec_hash')!r}, this one {digest!r}; differs in: {', '.join(changed)}"
            raise ParameterError("--out", f"{out} holds another sweep ({detail}); use another folder or remove it")
        return
    atomic_write_text(meta_path, json.dumps({"spec_hash": digest, "spec": spec.model_dump(mode="json"),
                                             "n_runs": exp.n_runs, "chunk_size": spec.chunk_size}, indent=2) + "\n")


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
    process group prints no worker tracebacks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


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


def _dask(address: str) -> Callable[..., Iterator[tuple[int, bytes]]]:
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
        else:
            try:
                client = Client(address, timeout="10s")
            except (OSError, ValueError, TypeError) as exc:
                raise ParameterError("--dask", f"cannot reach a scheduler at {address!r} ('local' or tcp://host:port): "
                                               f"{exc}") from None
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


def warm_up(exp: Expansion) -> None:
    """Compile (or load) the engine for each controller in this process, so workers load it from the
    disk cache instead of all compiling at once."""
    for c in exp.spec.controllers:
        planned = exp.run(exp.spec.controllers.index(c))
        try:
            settings = exp.scenario.settings(planned.overrides)
            short = exp.scenario.settings({**planned.overrides, "t_final": 2.0 / float(getattr(settings, "rate_hz", 1000.0))})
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


def run_sweep(spec: SweepSpec, out: Path, *, workers: int | None = None, dask: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> tuple[Path, dict[str, Any]]:
    """Run (or resume) a sweep into ``out``; returns the path of ``runs.parquet`` and run statistics."""
    exp = Expansion(spec)
    _check_report_keys(exp)
    for message in exp.check_all():
        warnings.warn(message, GainConditionWarning, stacklevel=2)
    prepare_folder(out, spec, exp)
    size = spec.chunk_size
    n_chunks = math.ceil(exp.n_runs / size)
    ranges = [(k, k * size, min(exp.n_runs, (k + 1) * size)) for k in range(n_chunks)]
    tag = chunk_tag(spec)
    todo = [c for c in ranges if not _chunk_ok(_chunk_path(out, c[0]), c[2] - c[1], tag)]
    n_workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
    executor = _dask(dask) if dask else (_processes if n_workers > 1 and len(todo) > 1 else _inline)
    started = time.perf_counter()
    done_runs = exp.n_runs - sum(c[2] - c[1] for c in todo)
    if progress:
        progress(done_runs, exp.n_runs)
    if todo:
        warm_up(exp)
        spec_json = spec.model_dump_json()
        sizes = {k: stop - start for k, start, stop in todo}
        for k, data in executor(spec_json, todo, str(out), n_workers):
            atomic_write_bytes(_chunk_path(out, k), data)
            done_runs += sizes[k]
            if progress:
                progress(done_runs, exp.n_runs)
    table_path = out / "runs.parquet"
    _concatenate(out, ranges, table_path)
    stats = {"runs": exp.n_runs, "computed": sum(c[2] - c[1] for c in todo), "chunks": n_chunks,
             "wall_s": time.perf_counter() - started, "workers": n_workers, "executor": f"dask {dask}" if dask else
             ("processes" if executor is _processes else "inline")}
    return table_path, stats


def _concatenate(out: Path, ranges: list[tuple[int, int, int]], target: Path, group_rows: int = 65_536) -> None:
    """Stream the chunks into ``runs.parquet`` (written to a temporary file, then renamed), in row
    groups of about ``group_rows`` rows (one per chunk would make the footer grow with the sweep)."""
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    writer = None
    pending: list[Any] = []
    rows = 0

    def flush() -> None:
        nonlocal rows
        if pending:
            writer.write_table(pa.concat_tables(pending))  # type: ignore[union-attr]
            pending.clear()
            rows = 0

    try:
        for k, _start, _stop in ranges:
            table = pq.read_table(_chunk_path(out, k))
            if writer is None:
                writer = pq.ParquetWriter(tmp, table.schema)
            pending.append(table.cast(writer.schema))
            rows += table.num_rows
            if rows >= group_rows:
                flush()
        if writer is not None:
            flush()
            writer.close()
            writer = None
            os.replace(tmp, target)
    finally:
        if writer is not None:
            writer.close()
        tmp.unlink(missing_ok=True)


def load_runs(folder: str | Path) -> pd.DataFrame:
    """The sweep table of ``folder`` (``runs.parquet``)."""
    path = Path(folder) / "runs.parquet"
    if not path.exists():
        raise ParameterError("DIR", f"{path} does not exist (run 'adaptarm sweep' first)")
    return pq.read_table(path).to_pandas()


__all__ = ["columns", "load_runs", "replay_command", "run_chunk", "run_sweep"]
