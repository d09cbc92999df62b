"""Sweeps cannot mix, duplicate or lose runs, and never end in a traceback on a bad file, peer or disk.

* the spec's identity holds the content of its ``urdf:`` file: an edited arm is refused, a moved
  checkout resumes;
* every chunk records its runs and a checksum; a swapped, edited or stale chunk is recomputed (or
  refused, naming the file), so every run appears exactly once;
* workers die with their parent (SIGKILL);
* damaged ``runs.parquet`` / ``sweep.json``: exit 2, one line naming the file;
* ``--dask`` to a peer that is not a scheduler: exit 2 within the timeout, naming the address;
* a full disk: exit 2 naming the folder, finished chunks whole;
* ``--workers`` capped at the chunks and the memory, with a note.
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from rich.console import Console

from adaptarm import cli
from adaptarm.errors import ParameterError
from adaptarm.sweeps import execute, load_runs, load_spec, parse_spec, run_sweep
from adaptarm.sweeps.execute import ChunkWarning, _chunk_problem, cap_workers, chunk_tag, probe_scheduler

pytest.importorskip("numba")

# 8 runs in 2 chunks of 4; kn >= 0.5 keeps every run clear of the gain-condition warning
TINY = {"scenario": "thesis-ch4", "controllers": ["pac"], "chunk_size": 4, "settings": {"t_final": 0.2},
        "grid": [{"key": "kn", "linspace": [0.5, 2.0, 8]}]}
TINY_TOML = ('scenario = "thesis-ch4"\ncontrollers = ["pac"]\nchunk_size = 4\n[settings]\nt_final = 0.2\n'
             '[[grid]]\nkey = "kn"\nlinspace = [0.5, 2.0, 8]\n')


def _table(folder):
    return load_runs(folder).drop(columns=["wall_time_s"])


def _cli(argv, monkeypatch, capsys, deadline_s=240.0):
    """``adaptarm ARGV`` in this process with a wide console (one message, one line); in a thread with a
    generous deadline, so that a hang fails the test instead of the suite.  Returns (code, stderr)."""
    buf = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=buf, width=10_000, soft_wrap=True, color_system=None,
                                                    emoji=False, highlight=False))
    box: dict = {}

    def target() -> None:
        try:
            box["code"] = cli.main(list(argv))
        except BaseException as exc:  # noqa: BLE001 - a traceback the CLI let through: shown by the test
            import traceback

            box["code"] = None
            box["traceback"] = traceback.format_exc()
            box["exc"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(deadline_s)
    assert not thread.is_alive(), f"adaptarm {' '.join(map(str, argv))} still running after {deadline_s:g} s"
    err = buf.getvalue() + capsys.readouterr().err
    assert "traceback" not in box, box["traceback"]
    return box["code"], err


def _one_error_line(err):
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A finished tiny sweep (copy it before damaging it)."""
    folder = tmp_path_factory.mktemp("swept") / "s"
    run_sweep(parse_spec(TINY), folder, workers=1)
    return folder


def _copy(swept, tmp_path):
    target = tmp_path / "s"
    shutil.copytree(swept, target)
    return target


# -- 3. chunk integrity ------------------------------------------------------------------------------------


def test_a_chunk_copied_over_another_is_recomputed_not_duplicated(swept, tmp_path):
    folder = _copy(swept, tmp_path)
    chunks = folder / "chunks"
    shutil.copy(chunks / "chunk-000001.parquet", chunks / "chunk-000000.parquet")
    (folder / "runs.parquet").unlink()
    with pytest.warns(ChunkWarning, match=r"chunk-000000\.parquet: holds runs 4-7, not runs 0-3"):
        _, stats = run_sweep(parse_spec(TINY), folder, workers=1)
    assert stats["computed"] == 4
    df = load_runs(folder)
    assert df["run"].tolist() == list(range(8))  # each run exactly once
    pd.testing.assert_frame_equal(_table(folder), _table(swept))


def test_a_chunk_whose_values_were_edited_fails_its_checksum_and_is_recomputed(swept, tmp_path):
    folder = _copy(swept, tmp_path)
    path = folder / "chunks" / "chunk-000001.parquet"
    table = pq.read_table(path)
    df = table.to_pandas()
    df.loc[0, "ise1"] = 123.0  # same runs, same metadata, another value
    import pyarrow as pa

    edited = pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(table.schema.metadata)
    pq.write_table(edited, path)
    assert _chunk_problem(path, 4, 8, chunk_tag(parse_spec(TINY)))[0] == "does not match its checksum (edited or damaged)"
    with pytest.warns(ChunkWarning, match="checksum"):
        _, stats = run_sweep(parse_spec(TINY), folder, workers=1)
    assert stats["computed"] == 4
    pd.testing.assert_frame_equal(_table(folder), _table(swept))


def test_the_assembly_checks_every_chunk_and_recomputes_a_wrong_one(tmp_path, monkeypatch):
    real = execute.run_chunk
    calls = []

    def wrong_once(spec_json, start, stop, out):  # the first chunk 0 comes back holding runs 4-7
        calls.append(start)
        if start == 0 and calls.count(0) == 1:
            return real(spec_json, 4, 8, out)
        return real(spec_json, start, stop, out)

    monkeypatch.setattr(execute, "run_chunk", wrong_once)
    with pytest.warns(ChunkWarning, match=r"chunk-000000\.parquet: holds runs 4-7"):
        _, stats = run_sweep(parse_spec(TINY), tmp_path / "s", workers=1)
    assert calls.count(0) == 2 and stats["computed"] == 12  # 8, and chunk 0 again
    assert load_runs(tmp_path / "s")["run"].tolist() == list(range(8))


def test_a_chunk_that_stays_wrong_is_refused_naming_its_file(tmp_path, monkeypatch, capsys):
    real = execute.run_chunk
    monkeypatch.setattr(execute, "run_chunk", lambda spec_json, start, stop, out: real(spec_json, 4, 8, out))
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"], monkeypatch, capsys)
    line = _one_error_line(err)
    assert code == 2 and "chunk-000000.parquet" in line and "even after recomputing" in line
    assert not (tmp_path / "o" / "runs.parquet").exists()


def test_assembly_reads_chunk_metadata_into_no_table_row(swept):
    meta = pq.read_schema(swept / "runs.parquet").metadata
    assert b"adaptarm_runs" not in meta and b"adaptarm_sha256" not in meta  # one chunk's own, not the table's
    for k, (start, stop) in enumerate([(0, 4), (4, 8)]):
        chunk = pq.read_schema(swept / "chunks" / f"chunk-{k:06d}.parquet").metadata
        assert chunk[b"adaptarm_runs"] == f"{start} {stop}".encode() and len(chunk[b"adaptarm_sha256"]) == 64


# -- 2. the spec's identity holds its URDF file's content -------------------------------------------------


def _urdf_spec(folder: Path) -> Path:
    from adaptarm.models.urdf import shipped_urdf

    folder.mkdir(parents=True)
    shutil.copy(shipped_urdf("two_link"), folder / "arm.urdf")
    (folder / "s.toml").write_text('scenario = "urdf:arm.urdf"\ncontrollers = ["pac"]\nchunk_size = 1\n'
                                   '[settings]\nt_final = 0.2\n[[grid]]\nkey = "delta[0]"\nvalues = [-0.6, -0.3, -0.1]\n')
    return folder / "s.toml"


def _kill_after_two_chunks(out: Path) -> None:
    """What a sweep killed after two of its three chunks leaves."""
    (out / "chunks" / "chunk-000002.parquet").unlink()
    (out / "runs.parquet").unlink()


def test_an_edited_urdf_between_a_kill_and_the_resume_is_refused(tmp_path):
    pytest.importorskip("pinocchio")
    spec_file = _urdf_spec(tmp_path / "checkout")
    out = tmp_path / "out"
    run_sweep(load_spec(spec_file), out, workers=1)
    _kill_after_two_chunks(out)
    arm = tmp_path / "checkout" / "arm.urdf"
    arm.write_text(arm.read_text().replace('<mass value="2.0"/>', '<mass value="3.0"/>'))
    with pytest.raises(ParameterError, match=r"--out: .*another sweep.*arm\.urdf \(urdf\) changed since the sweep started"):
        run_sweep(load_spec(spec_file), out, workers=1)
    assert not (out / "runs.parquet").exists()  # nothing assembled from both arms


def test_a_moved_checkout_resumes_its_urdf_sweep(tmp_path):
    pytest.importorskip("pinocchio")
    spec_file = _urdf_spec(tmp_path / "checkout")
    out = tmp_path / "out"
    run_sweep(load_spec(spec_file), out, workers=1)
    whole = _table(out)
    _kill_after_two_chunks(out)
    moved = tmp_path / "elsewhere" / "checkout"
    shutil.move(tmp_path / "checkout", moved)
    spec = load_spec(moved / "s.toml")
    assert spec.scenario == f"urdf:{(moved / 'arm.urdf').resolve()}"  # another absolute path, the same content
    _, stats = run_sweep(spec, out, workers=1)
    assert stats["computed"] == 1
    now = _table(out)
    pd.testing.assert_frame_equal(now.drop(columns=["command"]), whole.drop(columns=["command"]))
    assert now["command"].tolist() == [c.replace(str(tmp_path / "checkout"), str(moved)) for c in whole["command"]]
    # every replay command names the file where it is now, also the rows computed before the move


# -- 4. workers die with their parent ---------------------------------------------------------------------


def _proc_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, state) of every process (Linux /proc)."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            raw = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        rest = raw[raw.rindex(")") + 2:].split()
        table[int(entry)] = (int(rest[1]), rest[0])
    return table


def _descendants(pid: int) -> set[int]:
    table = _proc_table()
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, (ppid, _) in table.items() if ppid in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    table = _proc_table()
    return {p for p in pids if p in table and table[p][1] != "Z"}  # a zombie has ended


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_sigkilled_sweep_leaves_no_worker_alive(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "thesis-ch4"\ncontrollers = ["pac"]\nchunk_size = 1\n[settings]\nt_final = 300.0\n'
                    'record_every = 100\n[[grid]]\nkey = "kn"\nlinspace = [0.5, 2.0, 8]\n')
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "adaptarm", "sweep", str(spec), "--out", str(tmp_path / "o"),
                             "--workers", "2", "--json"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    everything: set[int] = set()
    try:
        deadline = time.monotonic() + 180
        workers: set[int] = set()
        while time.monotonic() < deadline and proc.poll() is None:
            children = _descendants(proc.pid)
            table = _proc_table()
            workers = {p for p in children if table.get(p, (0, ""))[0] != proc.pid}  # the fork server's children
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        assert proc.poll() is None and len(workers) >= 2, "the sweep did not start its workers"
        everything = _descendants(proc.pid)  # the fork server, its workers, the resource tracker
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        deadline = time.monotonic() + 60  # generous: a worker notices its parent's death at once
        while time.monotonic() < deadline and _alive(everything):
            time.sleep(0.1)
        left = _alive(everything)
        assert not left, f"still alive after their parent's SIGKILL: {sorted(left)}"
    finally:  # whatever happened, leave nothing of this sweep running
        if proc.poll() is None:
            everything |= _descendants(proc.pid)
            proc.kill()
        proc.wait()
        for pid in _alive(everything):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# -- 5. damaged sweep folders ----------------------------------------------------------------------------


def _edit_json(change):
    def damage(folder):
        info = json.loads((folder / "sweep.json").read_text())
        change(info)
        (folder / "sweep.json").write_text(json.dumps(info))
    return damage


def _write(name, data):
    def damage(folder):
        (folder / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    return damage


def _truncate_runs(folder):
    data = (folder / "runs.parquet").read_bytes()
    (folder / "runs.parquet").write_bytes(data[: len(data) // 2])


def _drop_column(name):
    def damage(folder):
        table = pq.read_table(folder / "runs.parquet")
        pq.write_table(table.drop_columns([name]), folder / "runs.parquet")
    return damage


def _runs_fifo(folder):
    (folder / "runs.parquet").unlink()
    os.mkfifo(folder / "runs.parquet")


def _pop(key):
    return _edit_json(lambda info: info.pop(key))


def _set(key, value):
    return _edit_json(lambda info: info.__setitem__(key, value))


SWEEP_JSON_DAMAGE = {
    "not JSON": (_write("sweep.json", "{broken"), "is not valid JSON"),
    "not UTF-8": (_write("sweep.json", b'{"spec_hash": "\xff"}'), "not UTF-8"),
    "empty": (_write("sweep.json", ""), "is empty"),
    "not an object": (_write("sweep.json", "[1, 2, 3]"), "is not a JSON object"),
    "no spec": (_pop("spec"), "has no 'spec'"),
    "no spec_hash": (_pop("spec_hash"), "has no 'spec_hash'"),
    "spec is a string": (_set("spec", "thesis-ch4"), "'spec' must be dict"),
    "n_runs is text": (_set("n_runs", "8"), "'n_runs' must be an integer"),
    "n_runs is a boolean": (_set("n_runs", True), "'n_runs' must be an integer"),
    "spec of the wrong shape": (_edit_json(lambda info: info["spec"].__setitem__("controllers", 5)), "controllers"),
    "spec with an unknown key": (_edit_json(lambda info: info["spec"].__setitem__("colour", 1)), "colour"),
    "nested 100000 deep": (_write("sweep.json", "[" * 100_000 + "]" * 100_000), "nested too deep"),
    "nested 100000 deep in the spec": (_write("sweep.json", '{"spec": ' + '{"a": ' * 100_000 + "1" + "}" * 100_001),
                                       "nested too deep"),
}
if hasattr(os, "mkfifo"):  # POSIX
    SWEEP_JSON_DAMAGE["a FIFO"] = (lambda f: (f / "sweep.json").unlink() or os.mkfifo(f / "sweep.json"), "is a FIFO")
    SWEEP_JSON_DAMAGE["a link to /dev/zero"] = (
        lambda f: (f / "sweep.json").unlink() or (f / "sweep.json").symlink_to("/dev/zero"), "is a character device")
RUNS_DAMAGE = {
    "truncated runs.parquet": (_truncate_runs, "runs.parquet cannot be read as a sweep table"),
    "garbage runs.parquet": (_write("runs.parquet", b"PAR1 not a parquet file at all"), "runs.parquet cannot be read"),
    "empty runs.parquet": (_write("runs.parquet", b""), "runs.parquet cannot be read"),
    "runs.parquet without 'diverged'": (_drop_column("diverged"), "no column 'diverged'"),
    "runs.parquet without 'controller'": (_drop_column("controller"), "no column 'controller'"),
    "runs.parquet without a joint's metric": (_drop_column("ise2"), "no column 'ise2'"),
    "runs.parquet without any ise": (lambda f: _drop_column("ise1")(f) or _drop_column("ise2")(f), "no column 'ise1'"),
    "runs.parquet with a text metric": (lambda f: pq.write_table(pq.read_table(f / "runs.parquet").set_column(
        pq.read_table(f / "runs.parquet").column_names.index("ist1"), "ist1",
        pq.read_table(f / "runs.parquet").column("ist1").cast("string")), f / "runs.parquet"), "column 'ist1' has type"),
    "runs.parquet without a varied setting": (_drop_column("kn"), "no column 'kn'"),
}
if hasattr(os, "mkfifo"):
    RUNS_DAMAGE["runs.parquet is a FIFO"] = (_runs_fifo, "runs.parquet is a FIFO")


@pytest.mark.parametrize("case", [*SWEEP_JSON_DAMAGE, *RUNS_DAMAGE])
def test_sweep_report_on_a_damaged_folder_exits_2_with_one_line_naming_the_file(swept, tmp_path, monkeypatch, capsys,
                                                                                case):
    damage, says = {**SWEEP_JSON_DAMAGE, **RUNS_DAMAGE}[case]
    folder = _copy(swept, tmp_path)
    damage(folder)
    code, err = _cli(["sweep-report", str(folder)], monkeypatch, capsys)
    line = _one_error_line(err)
    name = "sweep.json" if case in SWEEP_JSON_DAMAGE else "runs.parquet"
    assert code == 2 and str(folder / name) in line and says in line, line


@pytest.mark.parametrize("case", list(SWEEP_JSON_DAMAGE))
def test_a_sweep_resuming_into_a_folder_with_a_damaged_sweep_json_exits_2_naming_it(swept, tmp_path, monkeypatch,
                                                                                   capsys, case):
    damage, says = SWEEP_JSON_DAMAGE[case]
    folder = _copy(swept, tmp_path)
    damage(folder)
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(folder), "--workers", "1"], monkeypatch, capsys)
    line = _one_error_line(err)
    assert code == 2 and str(folder / "sweep.json") in line and "damaged" in line and says in line, line


# -- 7. a --dask peer that is not a scheduler ------------------------------------------------------------


class _Server:
    """A TCP server on localhost that answers each connection with ``reply`` (and then holds it open)."""

    def __init__(self, reply: bytes | None) -> None:
        self.reply = reply
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.conns: list[socket.socket] = []
        self.stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(conn)
            if self.reply is not None:
                try:
                    conn.sendall(self.reply)
                except OSError:
                    pass

    def close(self) -> None:
        self.stop.set()
        for c in self.conns:
            c.close()
        self.sock.close()


PEERS = {
    "answers HTTP": b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
    "sends a short frame": struct.pack("Q", 4) + b"abcd",
    "sends frame lengths that do not add up": struct.pack("Q", 24) + struct.pack("Q", 1) + struct.pack("Q", 99) + b"12345678",
    "sends three bytes": b"abc",
    "accepts and never answers": None,
}


@pytest.mark.parametrize("peer", list(PEERS))
def test_dask_to_a_peer_that_is_not_a_scheduler_exits_2_naming_it(tmp_path, monkeypatch, capsys, peer):
    monkeypatch.setattr(execute, "DASK_CONNECT_TIMEOUT_S", 2.0)
    server = _Server(PEERS[peer])
    try:
        spec = tmp_path / "s.toml"
        spec.write_text(TINY_TOML)
        address = f"tcp://127.0.0.1:{server.port}"
        code, err = _cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--dask", address], monkeypatch, capsys,
                         deadline_s=120.0)  # a generous bound: today's client waits without end
    finally:
        server.close()
    line = _one_error_line(err)
    assert code == 2 and line.startswith("error: --dask: ") and address in line, line
    assert not (tmp_path / "o" / "chunks").exists()  # refused before any work


def test_dask_to_a_closed_port_exits_2_naming_it(tmp_path, monkeypatch, capsys):
    sock = socket.create_server(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--dask", f"tcp://127.0.0.1:{port}"],
                     monkeypatch, capsys)
    assert code == 2 and f"127.0.0.1:{port}" in _one_error_line(err)


def test_the_probe_accepts_a_real_scheduler_and_the_sweep_runs_on_it(tmp_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        probe_scheduler(cluster.scheduler_address, 10.0)
        _, stats = run_sweep(parse_spec(TINY), tmp_path / "d", dask=cluster.scheduler_address)
    assert stats["executor"].startswith("dask tcp://") and load_runs(tmp_path / "d")["run"].tolist() == list(range(8))


# -- 8. a full disk --------------------------------------------------------------------------------------


def _enospc(path):
    return OSError(errno.ENOSPC, "No space left on device", str(path))


def test_a_full_disk_while_writing_a_chunk_exits_2_naming_the_folder_and_keeps_finished_chunks(
        swept, tmp_path, monkeypatch, capsys):
    real = execute.atomic_write_bytes
    writes = []

    def fill_up(path, data):
        writes.append(Path(path).name)
        if len(writes) >= 2:
            raise _enospc(path)
        real(path, data)

    monkeypatch.setattr(execute, "atomic_write_bytes", fill_up)
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    out = tmp_path / "o"
    code, err = _cli(["sweep", str(spec), "--out", str(out), "--workers", "1"], monkeypatch, capsys)
    line = _one_error_line(err)
    assert code == 2 and line.startswith("error: --out: no space left on the device of ") and str(out) in line, line
    assert "writing chunks/chunk-000001.parquet" in line
    assert "1 of 2 chunks are finished and kept whole" in line and "run the same command again" in line
    tag = chunk_tag(parse_spec(TINY))
    assert _chunk_problem(out / "chunks" / "chunk-000000.parquet", 0, 4, tag)[0] is None  # whole
    assert not (out / "chunks" / "chunk-000001.parquet").exists() and not (out / "runs.parquet").exists()
    monkeypatch.setattr(execute, "atomic_write_bytes", real)
    _, stats = run_sweep(parse_spec(TINY), out, workers=1)  # space again: it resumes
    assert stats["computed"] == 4
    pd.testing.assert_frame_equal(_table(out), _table(swept))


def test_a_full_disk_while_assembling_runs_parquet_exits_2_and_leaves_no_partial_table(
        swept, tmp_path, monkeypatch, capsys):
    folder = _copy(swept, tmp_path)
    (folder / "runs.parquet").unlink()

    class FullWriter(pq.ParquetWriter):
        def write_table(self, table, *args, **kwargs):
            raise OSError(errno.ENOSPC, "[Errno 28] Error writing bytes to file. Detail: [errno 28] No space left on device")

    monkeypatch.setattr(execute.pq, "ParquetWriter", FullWriter)
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(folder), "--workers", "1"], monkeypatch, capsys)
    line = _one_error_line(err)
    assert code == 2 and "no space left on the device of" in line and "2 of 2 chunks" in line, line
    assert "writing runs.parquet" in line
    assert not (folder / "runs.parquet").exists() and not list(folder.glob(".*.tmp"))


def test_a_full_disk_before_the_first_chunk_exits_2_naming_sweep_json(tmp_path, monkeypatch, capsys):
    def full(path, text):
        raise _enospc(path)

    monkeypatch.setattr(execute, "atomic_write_text", full)
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"], monkeypatch, capsys)
    line = _one_error_line(err)
    assert code == 2 and "no space left on the device of" in line and "writing sweep.json" in line, line


# -- 9. workers capped at the chunks and the memory ------------------------------------------------------


def test_workers_are_capped_at_the_chunks_with_a_note(tmp_path, monkeypatch, capsys):
    from adaptarm.simulation import simulator

    monkeypatch.setattr(simulator, "available_memory", lambda: 64 * 1024**3)  # the chunks decide, not this machine
    spec = tmp_path / "s.toml"
    spec.write_text(TINY_TOML)
    code, err = _cli(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1000", "--json"], monkeypatch,
                     capsys)
    assert code == 0, err
    assert "note: using 2 workers, not 1000: 2 chunks to compute" in err


def test_workers_are_capped_at_what_the_memory_holds(monkeypatch):
    from adaptarm.simulation import simulator
    from adaptarm.sweeps import Expansion

    exp = Expansion(parse_spec({**TINY, "chunk_size": 1}))
    monkeypatch.setattr(simulator, "available_memory", lambda: 1024**3)  # 1 GiB: three 256 MiB workers at most
    n, note = cap_workers(16, 8, exp, explicit=True)
    assert n == 3 and note is not None and "not 16" in note and "GiB of memory available" in note
    n, note = cap_workers(16, 8, exp, explicit=False)  # the default (all cores): said too, since memory decided
    assert n == 3 and note is not None
    monkeypatch.setattr(simulator, "available_memory", lambda: 64 * 1024**3)
    assert cap_workers(4, 8, exp, explicit=False) == (4, None)  # nothing to say
    assert cap_workers(4, 2, exp, explicit=False) == (2, None)  # the default is quietly one per chunk
