"""Ctrl-C and SIGTERM stop run, reproduce and sweep within about a second: exit 130, one line, no
half-written file, and the job resumes to completion.

These signal another process whose work is not paced by any clock a test could drive: they follow the
wall clock (``wallclock``).  The wait before the signal (the command must be past its start-up) and
the bound on how soon it stops are scaled by the machine's load (:func:`tests.support_clock.load_factor`).
The hardware runner's signals are tested on a simulated clock (tests/test_hardware.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .support_clock import load_factor

pytestmark = [pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals"), pytest.mark.wallclock]
ADAPTARM = [sys.executable, "-m", "adaptarm.cli"]


def _start(args, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    # a shell without job control starts background jobs with SIGINT ignored, and Python keeps an
    # inherited SIG_IGN: give the command the default disposition, as a terminal's foreground job has
    return subprocess.Popen([*ADAPTARM, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, preexec_fn=_default_sigint)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt(proc, sig, after_s, wait_for=None):
    """Wait for ``wait_for()`` (if given), then ``after_s`` seconds scaled by the load, then send ``sig``:
    the exit code, the seconds from the signal to the exit, stdout and stderr."""
    deadline = time.monotonic() + 120 * load_factor()
    while wait_for is not None and not wait_for() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(after_s * load_factor())
    assert proc.poll() is None, proc.communicate()
    sent = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    return proc.returncode, time.monotonic() - sent, out, err


def _leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_long_run_stops_within_a_second(tmp_path, sig):
    out = tmp_path / "run"
    proc = _start(["run", "thesis-ch4", "--set", "t_final=20000", "--set", "record_every=1000", "--out", str(out)],
                  tmp_path)
    rc, latency, _, err = _interrupt(proc, sig, 6.0)
    assert rc == 130 and "Traceback" not in err and "interrupted" in err
    assert latency < 3.0 * load_factor()
    assert not (out / "trace.parquet").exists() and not (out / "summary.json").exists() and not _leftovers(out)


def test_reproduce_stops_and_resumes(tmp_path):
    out = tmp_path / "rep"
    args = ["reproduce", "--out", str(out), "--skip-sensitivity", "--set", "t_final=2"]
    first_summary = out / "ch4" / "runs" / "default-sac" / "summary.json"
    proc = _start(args, tmp_path)
    rc, latency, _, err = _interrupt(proc, signal.SIGINT, 0.3, wait_for=first_summary.exists)
    assert rc == 130 and "Traceback" not in err and latency < 3.0 * load_factor()
    assert not _leftovers(out) and not (out / "report.md").exists()
    done = subprocess.run([*ADAPTARM, *args], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert done.returncode == 0, done.stderr
    assert (out / "report.md").exists() and "StoreWarning" not in done.stderr


def test_a_sweep_stops_its_workers_and_resumes(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "thesis-ch4"\ncontrollers = ["pac"]\nchunk_size = 2\n[settings]\nt_final = 3.0\n'
                    '[[grid]]\nkey = "kn"\nlinspace = [0.1, 1.0, 12]\n')
    out = tmp_path / "sw"
    chunks = out / "chunks"
    proc = _start(["sweep", str(spec), "--out", str(out), "--workers", "2"], tmp_path)
    rc, latency, _, err = _interrupt(proc, signal.SIGTERM, 0.0,
                                     wait_for=lambda: chunks.exists() and any(chunks.glob("chunk-*.parquet")))
    # a finished chunk, not the temporary file of one being written (atomic writes rename at the end)
    assert rc == 130 and "Traceback" not in err and latency < 5.0 * load_factor()
    assert not _leftovers(out)
    done = subprocess.run([*ADAPTARM, "sweep", str(spec), "--out", str(out), "--workers", "2", "--json"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert '"runs": 12' in done.stdout and '"computed": 12' not in done.stdout  # resumed, not redone


def test_an_interrupted_command_leaves_without_the_interpreters_shutdown(tmp_path):
    """After the interrupt has unwound (files whole, workers stopped, one line said), the console script
    leaves by ``os._exit``: the interpreter's shutdown took 1.3-1.8 s at a load of 6-8 (issue 22), which
    an atexit hook registered before the command stands for here: it must not run."""
    code = ("import atexit, sys\n"
            "atexit.register(lambda: print('shutdown ran', flush=True))\n"
            "from adaptarm import cli\n"
            f"sys.argv = ['adaptarm', 'run', 'thesis-ch4', '--set', 't_final=20000', '--set', 'record_every=1000', "
            f"'--out', {str(tmp_path / 'run')!r}]\n"
            "cli.entry()\n")
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, preexec_fn=_default_sigint)
    rc, _, out, err = _interrupt(proc, signal.SIGINT, 6.0)
    assert rc == 130 and "interrupted" in err and "Traceback" not in err
    assert "shutdown ran" not in out
