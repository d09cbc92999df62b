"""Resource guards of `hw run`: a full disk stops the arm first and ends in one clear line, with run.json
saying what happened; a run's memory does not grow with its duration or rate (the cycle-timing
statistics are histograms), and a log chunk too big for the memory is refused."""

import errno
import io
import json
import tracemalloc

import numpy as np
import pytest

import adaptarm.hardware.log as hwlog
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware import BackendError, SimBackend, build_setup, parse_config, run
from adaptarm.hardware.log import read_log_table
from adaptarm.hardware.runner import CycleStats, make_backend

CONFIG = ('scenario = "qarm-deficiency60"\ncontroller = "pd"\nduration = 2.0\nsoft_start = 0.0\nlog_chunk = 100\n'
          "[sim]\npaced = false\n")


def _no_space():
    return OSError(errno.ENOSPC, "No space left on device")


class FullDisk(io.BufferedWriter):
    """log.arrow on a disk that fills at its ``fail_at``-th flush (one per batch): that flush and every
    write after it fail with ENOSPC, as on a full filesystem."""

    fail_at = 0
    flushes = 0

    def __init__(self, raw):
        super().__init__(raw)
        self.full = False

    def flush(self):
        FullDisk.flushes += 1
        if self.fail_at and FullDisk.flushes >= self.fail_at:
            self.full = True
        if self.full:
            raise _no_space()
        super().flush()

    def write(self, data):
        if self.full:
            raise _no_space()
        return super().write(data)


@pytest.fixture
def full_disk(monkeypatch):
    """``full_disk(n)``: log.arrow's disk fills at its n-th flush (0: never); ``events`` records the
    order of the writes of run.json and the arm's stop."""
    events = []
    real_write = hwlog.atomic_write_text

    def write_run_json(path, text):
        events.append(("run.json", json.loads(text)["status"]))
        if getattr(write_run_json, "fail_after", None) is not None and len(events) > write_run_json.fail_after:
            raise _no_space()
        real_write(path, text)

    def setup(fail_at, run_json_fails_after=None):
        FullDisk.fail_at, FullDisk.flushes = fail_at, 0
        write_run_json.fail_after = run_json_fails_after
        monkeypatch.setattr(hwlog, "open", lambda path, mode: FullDisk(io.FileIO(path, "w")), raising=False)
        monkeypatch.setattr(hwlog, "atomic_write_text", write_run_json)
        return events

    return setup


class Watched(SimBackend):
    def __init__(self, setup, events):
        super().__init__(setup)
        self.events = events

    def stop(self):
        self.events.append(("stop", None))
        super().stop()


def _flushes_of_a_whole_run(tmp_path, full_disk):
    full_disk(0)
    (tmp_path / "arm.toml").write_text(CONFIG)
    assert main(["hw", "run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "whole")]) == 0
    return FullDisk.flushes


# when the disk fills: the flush that fails (of log.arrow's 14), and the samples written before it
WHEN = {"mid-run": (4, 200), "last chunk": (12, 1000), "end marker": (13, 1001)}


@pytest.mark.parametrize("when", list(WHEN))
def test_a_full_disk_stops_the_arm_first_and_run_json_says_so(tmp_path, full_disk, capsys, when):
    # the flushes of log.arrow: the empty batch, 10 chunks, the last sample, the end marker, the close
    flushes = _flushes_of_a_whole_run(tmp_path, full_disk)
    assert flushes == 14
    fail_at, written = WHEN[when]  # the 3rd chunk's flush, the last sample's, the end-of-stream marker's
    events = full_disk(fail_at)
    events.clear()
    cfg = parse_config({"scenario": "qarm-deficiency60", "controller": "pd", "duration": 2.0, "soft_start": 0.0,
                        "log_chunk": 100})
    backend = Watched(build_setup(cfg), events)
    out = run(cfg, backend, tmp_path / "log", paced=False)
    assert out.status == "log_failed" and out.trip.rule == "log" and "No space left on device" in out.log_error
    assert not out.log_incomplete and not backend.torque_on and np.all(backend.writes[-1] == 0)
    assert events == [("run.json", "running"), ("stop", None), ("run.json", "log_failed")]  # the arm first
    info, table = read_log_table(tmp_path / "log")
    assert info["status"] == "log_failed" and "No space left on device" in info["log_error"]
    assert table.num_rows == info["samples"] == out.samples == written
    # the command line: one line naming --out, no traceback
    full_disk(fail_at)
    assert main(["hw", "run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "cli")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err and err.count("error:") == 1
    assert (f"error: --out: cannot write {tmp_path / 'cli' / 'log.arrow'}: No space left on device; the arm was "
            "stopped first (zero PWM, torque off); run.json records it (status log_failed)") in err
    assert json.loads((tmp_path / "cli" / "run.json").read_text())["status"] == "log_failed"


def test_a_disk_too_full_for_run_json_too_says_the_folder_is_incomplete(tmp_path, full_disk, capsys):
    (tmp_path / "arm.toml").write_text(CONFIG)
    full_disk(4, run_json_fails_after=1)  # run.json at the start, then nothing more
    assert main(["hw", "run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "log")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err and "No space left on device; the arm was stopped first" in err
    assert f"{tmp_path / 'log' / 'run.json'} could not be written either: the log folder is incomplete" in err
    info, table = read_log_table(tmp_path / "log")  # what a crash leaves: it loads up to its last whole chunk
    assert info["status"] == "running" and table.num_rows == 200


class StopsAfter(SimBackend):
    """The simulated arm, whose bus fails at its 50th reading (a run that would otherwise last a day)."""

    def read(self):
        self.reads = getattr(self, "reads", 0) + 1
        if self.reads == 50:
            raise BackendError("the bus went quiet")
        return super().read()


def test_a_day_long_run_at_100_khz_holds_no_per_cycle_memory(tmp_path, monkeypatch):
    # 8.64e9 cycles: per-cycle timing arrays would need 150 GiB; the preflight's scan of the whole
    # trajectory (about 7 s for a day) is not what this test is about
    monkeypatch.setattr("adaptarm.hardware.runner.preflight", lambda *a, **k: [])
    cfg = parse_config({"scenario": "qarm-deficiency60", "controller": "pd", "duration": 86400.0, "soft_start": 0.0,
                        "settings": {"rate_hz": 1e5}})
    setup = build_setup(cfg)
    backend = StopsAfter(setup)
    tracemalloc.start()
    try:
        out = run(cfg, backend, tmp_path / "log", setup=setup, paced=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert out.status == "tripped" and out.trip.rule == "communication" and out.samples == 49
    assert peak < 64 * 1024**2, f"{peak / 1024**2:.0f} MiB"
    assert out.timing["missed"] == 0 and out.timing["compute_median_us"] > 0
    assert not make_backend("sim", cfg, setup).record  # the command line's sim arm keeps no history of its writes


def test_cycle_statistics_are_the_percentiles_within_their_resolution():
    rng = np.random.default_rng(11)
    compute = rng.lognormal(np.log(120e-6), 0.4, 20_001)
    jitter = np.where(rng.random(20_001) < 0.3, 0.0, rng.exponential(30e-6, 20_001))
    stats = CycleStats()
    for c, j in zip(compute, jitter, strict=True):
        stats.add(float(c), float(j), late=bool(c > 300e-6))
    t = stats.timing(n_skipped=5)
    for got, want in ((t["compute_median_us"], np.percentile(compute, 50, method="closest_observation")),
                      (t["compute_p99_us"], np.percentile(compute, 99, method="closest_observation")),
                      (t["jitter_p99_us"], np.percentile(jitter, 99, method="closest_observation"))):
        assert got == pytest.approx(1e6 * want, rel=0.006)
    assert stats.percentile("jitter", 10) == 0.0  # zero is its own bin
    assert t["missed"] == int(np.sum(compute > 300e-6)) + 5 and t["skipped"] == 5
    assert t["missed_fraction"] == pytest.approx(t["missed"] / 20_006)
    assert CycleStats().timing(0) == {"compute_median_us": 0.0, "compute_p99_us": 0.0, "jitter_p99_us": 0.0,
                                      "io_median_us": 0.0, "io_p99_us": 0.0,
                                      "late_by": {"wake-up": 0, "bus I/O": 0, "compute": 0},
                                      "missed": 0, "skipped": 0, "missed_fraction": 0.0}


def test_a_log_chunk_too_big_for_the_memory_is_refused_naming_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("adaptarm.simulation.simulator.available_memory", lambda: 1024**3)
    (tmp_path / "arm.toml").write_text(CONFIG.replace("log_chunk = 100", "log_chunk = 1000000"))
    assert main(["hw", "run", str(tmp_path / "arm.toml"), "--out", str(tmp_path / "log")]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err and "error: log_chunk: 1,000,000 samples of 35 columns need about 0.52 GiB" in err
    assert "and 1 GiB are available: at most 958,698 fit" in err
    with pytest.raises(ParameterError, match="log_chunk"):
        from adaptarm.hardware.runner import check_log_memory

        check_log_memory(1_000_000, 45)
    assert not (tmp_path / "log" / "log.arrow").exists()  # refused before anything is written or moves
