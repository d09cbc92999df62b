"""Issue 20, item 5: ``reproduce``'s Table 4.1 has a "certified gains" column per law, with the values of
the runs under the best certified gains, made once and then reused from the artifact cache.

Cheap configuration: chapter 4 only, 0.5 s runs, no sensitivity, and a two-point grid (rho = 0.35, the
thesis's, and rho = 4.1, above the bound) so that each search is two runs.
"""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from adaptarm.reports import ch4, ch4_certified
from adaptarm.reports.reproduce import reproduce_thesis
from adaptarm.scenarios import get_scenario

SMALL = {"t_final": 0.5}
TINY_GRID = {"rho": [0.35, 4.1], "kn": [0.5], "kr": [[0.55, 0.6]]}


@pytest.fixture()
def report(tmp_path, monkeypatch):
    monkeypatch.setattr(ch4_certified, "GRID", TINY_GRID)
    paths = reproduce_thesis(tmp_path, sensitivity=False, chapter5=False, overrides=SMALL)
    return tmp_path, paths


def _table_4_1_lines(md: str) -> list[str]:
    start = md.index("## Table 4.1 beside the thesis")
    block = md[start:].split("\n\n")[1]
    return block.splitlines()


def test_table_4_1_has_the_certified_columns_with_the_runs_values(report):
    root, paths = report
    md = paths["markdown"].read_text()
    header, _, *rows = _table_4_1_lines(md)
    cells = [c.strip() for c in header.strip("|").split("|")]
    assert {"SAC certified gains", "BAC certified gains", "PAC certified gains"} <= set(cells)
    answer = json.loads((root / ch4_certified.ARTIFACT).read_text())
    scenario = get_scenario("thesis-ch4")
    for law in ("bac", "pac"):
        best = answer[law]["best_certified"]
        assert best["gains"]["rho"] == 4.1 and best["certified"] and not best["open_premises"]
        assert answer[law]["reference"]["gains"]["rho"] == 0.35 and not answer[law]["reference"]["certified"]
        # the column is the run of those gains with the chapter's settings: run it here, independently
        run = scenario.run(scenario.settings({**SMALL, "record_every": ch4.TRACE_EVERY, **best["gains"]}), law)
        want = [*run.metrics.ise, *run.metrics.ist]
        col = cells.index(f"{law.upper()} certified gains")
        for i, row in enumerate(rows[:4]):
            shown = float([c.strip() for c in row.strip("|").split("|")][col])
            assert shown == pytest.approx(want[i], rel=5e-4)  # printed with 4 significant digits
        assert ch4_certified.table_values(answer)[law] == pytest.approx(want, rel=1e-12)
    sac = cells.index("SAC certified gains")
    assert all(row.strip("|").split("|")[sac].strip() == "not certifiable" for row in rows[:4])
    assert "SAC: not certifiable" in md and "Lambda = I (delta = 0)" in md and "max |delta| over the region = 0.75" in md
    assert "### The certified-gains columns" in md and (root / "ch4" / "certified-search-pac" / "certificate.json").exists()


def test_a_second_reproduce_reuses_the_search(report, monkeypatch, caplog):
    root, paths = report
    calls = []
    monkeypatch.setattr(ch4_certified, "_compute", lambda *a: calls.append(a) or {})
    with caplog.at_level(logging.INFO, logger="adaptarm.reports"):
        again = reproduce_thesis(root, sensitivity=False, chapter5=False, overrides=SMALL)
    assert calls == []  # nothing searched again
    (line,) = [r.getMessage() for r in caplog.records if r.name == "adaptarm.reports"]
    assert "certified gains: 1 reused, 0 made" in line and "runs: 3 loaded from the store, 0 computed" in line
    assert "PAC certified gains" in again["markdown"].read_text()


def test_another_grid_is_another_search(report, monkeypatch):
    root, _ = report
    calls = []
    original = ch4_certified._compute
    monkeypatch.setattr(ch4_certified, "_compute", lambda *a: calls.append(a) or original(*a))
    monkeypatch.setattr(ch4_certified, "GRID", {**TINY_GRID, "rho": [0.35, 20.0]})
    reproduce_thesis(root, sensitivity=False, chapter5=False, overrides=SMALL)
    assert len(calls) == 1
    answer = json.loads((root / ch4_certified.ARTIFACT).read_text())
    assert answer["pac"]["best_certified"]["gains"]["rho"] == 20.0


def test_table_4_1_without_certified_values_is_unchanged_and_with_them_places_them():
    results = {}
    for c in ch4.CONTROLLERS:
        scenario = get_scenario("thesis-ch4")
        results[c] = scenario.run(scenario.settings({"t_final": 0.2}), c)
    from adaptarm.analysis.perfect_tracking import TorqueIntegrals

    perfect = TorqueIntegrals(t_final=0.2, applied=np.array([1.0, 2.0]), commanded=np.array([4.0, 8.0]))
    plain = ch4._table_4_1(results, perfect)
    assert not any("certified" in c for c in plain.columns)
    table = ch4._table_4_1(results, perfect, {"sac": None, "bac": [1.0, 2.0, 3.0, 4.0], "pac": None}).set_index("metric")
    assert list(table["BAC certified gains"].iloc[:4]) == [1.0, 2.0, 3.0, 4.0]
    assert all(math.isnan(v) for v in table["PAC certified gains"].iloc[:4])  # none found: a dash, never a substitute
    assert list(table["SAC certified gains"].iloc[:4]) == ["not certifiable"] * 4
