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
    """What first_call reads of a numba dispatcher: its cache statistics."""

    def __init__(self, compiles: bool) -> None:
        self.stats = SimpleNamespace(cache_misses=Counter())
        self.compiles = compiles

    def __call__(self) -> None:
        if self.compiles:
            self.stats.cache_misses[("sig",)] += 1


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
    with compiled.first_call(fresh, "loop", parts):
        fresh.loop()
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2
    assert lines[0].startswith("compiling the sampled-data loop for model two-link-imi, controller pac")
    assert "cached on disk" in lines[0] and lines[1].startswith("compiled the sampled-data loop in ")
    caplog.clear()
    with compiled.first_call(fresh, "loop", parts):  # a second call in the same process: nothing
        fresh.loop()
    (tmp_path / "b").mkdir()
    loaded = _module(tmp_path / "b", compiles=False, on_disk=True)
    with compiled.first_call(loaded, "loop", parts):  # numba loads it from the disk cache: nothing
        loaded.loop()
    assert caplog.records == []


def test_the_cli_prints_the_compile_lines_on_stderr(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(compiled, "_on_disk", lambda module, name: False)  # as on a machine with an empty cache
    monkeypatch.setattr(compiled, "_ANNOUNCED", set())
    assert main(["run", "thesis-ch4", "--set", "t_final=0.1"]) == 0
    err = capsys.readouterr().err
    assert "compiling the sampled-data loop for model two-link-imi, controller pac" in err
    assert "compiled the sampled-data loop in" in err
