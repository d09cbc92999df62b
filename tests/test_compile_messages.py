"""A first compile is announced (issue 21, item 5): one line when it starts, one with its time when it
ends, on the ``adaptarm.compile`` logger, which the CLI prints on stderr; a load from the disk cache
says nothing."""

from __future__ import annotations

import logging
from collections import Counter
from types import SimpleNamespace

import pytest

pytest.importorskip("numba")

from adaptarm.cli import main  # noqa: E402
from adaptarm.simulation import compiled  # noqa: E402


class _Dispatcher:
    """What first_call uses of a numba dispatcher: its overloads, ``compile`` and cache statistics."""

    def __init__(self, compiles: bool) -> None:
        self.stats = SimpleNamespace(cache_misses=Counter())
        self.overloads: dict = {}
        self.compiles = compiles

    def compile(self, signature) -> None:
        if self.compiles:
            self.stats.cache_misses[signature] += 1
        self.overloads[signature] = "machine code"


def _module(tmp_path, compiles: bool, on_disk: bool):
    source = tmp_path / "sampled_loop_abc.py"
    source.write_text("")
    if on_disk:
        (tmp_path / "__pycache__").mkdir()
        (tmp_path / "__pycache__" / "sampled_loop_abc.loop-100.py311.nbi").write_bytes(b"")
    return SimpleNamespace(__name__=f"m{id(source)}{compiles}{on_disk}", __file__=str(source), CACHE=True,
                           loop=_Dispatcher(compiles))


@pytest.fixture
def parts():
    from adaptarm.actuators.chain import IdealActuation
    from adaptarm.scenarios import get_scenario
    from adaptarm.simulation.binding import LoopComponents

    sc = get_scenario("thesis-ch4")
    s = sc.build(sc.settings({"t_final": 0.1}), "pac")
    return LoopComponents(s.model, s.controller, s.trajectory, IdealActuation(s.effectiveness))


def test_a_compile_is_announced_with_its_time_and_a_cache_load_is_not(tmp_path, parts, caplog):
    caplog.set_level(logging.INFO, logger="adaptarm.compile")
    (tmp_path / "a").mkdir()
    fresh = _module(tmp_path / "a", compiles=True, on_disk=False)
    compiled.first_call(fresh, "loop", parts, 1.0)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2
    assert lines[0].startswith("compiling the sampled-data loop for model two-link-imi, controller pac")
    assert "cached on disk" in lines[0] and lines[1].startswith("compiled the sampled-data loop in ")
    caplog.clear()
    compiled.first_call(fresh, "loop", parts, 1.0)  # a second call in the same process: nothing
    (tmp_path / "b").mkdir()
    loaded = _module(tmp_path / "b", compiles=False, on_disk=True)
    compiled.first_call(loaded, "loop", parts, 1.0)  # numba loads it from the disk cache: nothing
    assert caplog.records == []


def test_a_signal_during_a_compile_stops_the_command(tmp_path):
    """Ctrl-C while numba compiles: the compile runs in a worker thread and the main thread, waiting in
    short joins, takes the KeyboardInterrupt (in the compiling thread LLVM's ctypes callbacks swallowed
    it, and the run went on to exit 0)."""
    import os
    import signal
    import subprocess
    import sys

    script = tmp_path / "slow_compile.py"
    script.write_text(
        "import ctypes, ctypes.util, os, signal, threading, time\n"
        "from types import SimpleNamespace\n"
        "from collections import Counter\n"
        "from adaptarm.simulation import compiled\n"
        "compiled.describe_components = lambda components: 'a fake loop'\n"
        "class Slow:\n"
        "    stats = SimpleNamespace(cache_misses=Counter())\n"
        "    overloads = {}\n"
        "    def compile(self, signature):\n"
        "        # busy in Python code called back from C, as numba is inside LLVM: a KeyboardInterrupt\n"
        "        # raised there is swallowed ('Exception ignored on calling ctypes callback function')\n"
        "        libc = ctypes.CDLL(ctypes.util.find_library('c'))\n"
        "        ptr = ctypes.POINTER(ctypes.c_int)\n"
        "        said = []\n"
        "        def compare(a, b):\n"
        "            if not said:  # the signal is sent once this is read: while C calls back into Python\n"
        "                said.append(print('compiling', flush=True))\n"
        "            sum(range(300))\n"
        "            return a[0] - b[0]\n"
        "        order = ctypes.CFUNCTYPE(ctypes.c_int, ptr, ptr)(compare)\n"
        "        deadline = time.monotonic() + 60\n"
        "        while time.monotonic() < deadline:\n"
        "            values = (ctypes.c_int * 2000)(*range(2000, 0, -1))\n"
        "            libc.qsort(values, 2000, ctypes.sizeof(ctypes.c_int), order)\n"
        "module = SimpleNamespace(__name__='m', __file__=__file__, CACHE=False, loop=Slow())\n"
        "try:\n"
        "    compiled.first_call(module, 'loop', None, 1.0)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "    raise SystemExit(130)\n"
        "raise SystemExit(0)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.stdout.readline().strip() == "compiling"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=50)  # the fake compile would take 60 s: stopping before that is the test
    assert proc.returncode == 130 and "interrupted" in out, err


def test_the_cli_prints_the_compile_lines_on_stderr(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(compiled, "_on_disk", lambda module, name: False)  # as on a machine with an empty cache
    monkeypatch.setattr(compiled, "_ANNOUNCED", set())
    compiled._compile_cached.cache_clear()  # a fresh module, as in a new process (loaded from the disk cache)
    assert main(["run", "thesis-ch4", "--set", "t_final=0.1"]) == 0
    err = capsys.readouterr().err
    assert "compiling the sampled-data loop for model two-link-imi, controller pac" in err
    assert "compiled the sampled-data loop in" in err
