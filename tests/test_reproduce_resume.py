"""A second ``reproduce`` with nothing new renders nothing; a changed input remakes exactly what depends on it.

Renders are counted where they happen (the PNG and the interactive script makers), never timed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from adaptarm.errors import ParameterError
from adaptarm.reports import artifacts, common, interactive, render
from adaptarm.reports.artifacts import ArtifactCache, ArtifactWarning, artifact_key
from adaptarm.reports.reproduce import reproduce_thesis
from adaptarm.simulation.result import SimulationResult

SMALL = {"t_final": 0.5}  # chapter 4 only, no sensitivity: 3 runs, 9 figures, each with its interactive twin
CH4_FIGURES = {f"ch4/figures/{c}_{k}.png" for c in ("sac", "bac", "pac") for k in ("tracking", "torque", "estimates")}


class Renders:
    """The artifacts actually made during a call, by name (PNG, interactive script, derived numbers)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.made: list[str] = []
        original_file, original_numbers = ArtifactCache.file, ArtifactCache.numbers
        renders = self

        def file(cache, name, kind, key, make):  # type: ignore[no-untyped-def]
            def counted() -> bytes:
                renders.made.append(name)
                return make()
            return original_file(cache, name, kind, key, counted)

        def numbers(cache, name, key, compute):  # type: ignore[no-untyped-def]
            def counted():  # type: ignore[no-untyped-def]
                renders.made.append(f"cache/{name}.json")
                return compute()
            return original_numbers(cache, name, key, counted)

        monkeypatch.setattr(ArtifactCache, "file", file)
        monkeypatch.setattr(ArtifactCache, "numbers", numbers)
        # and the drawing itself, counted apart from the cache's bookkeeping
        self.pngs = 0
        self.scripts = 0
        png, script = render.figure_png, interactive.figure_script

        def counted_png(fig):  # type: ignore[no-untyped-def]
            self.pngs += 1
            return png(fig)

        def counted_script(fig):  # type: ignore[no-untyped-def]
            self.scripts += 1
            return script(fig)

        monkeypatch.setattr(render, "figure_png", counted_png)
        monkeypatch.setattr(interactive, "figure_script", counted_script)

    def reset(self) -> None:
        self.made, self.pngs, self.scripts = [], 0, 0


def _digests(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((root / "ch4" / "figures").iterdir())}


@pytest.fixture()
def first(tmp_path, monkeypatch):
    renders = Renders(monkeypatch)
    paths = reproduce_thesis(tmp_path, sensitivity=False, chapter5=False, overrides=SMALL)
    assert renders.pngs == 9 and renders.scripts == 9  # every figure drawn once, PNG and interactive
    assert {n for n in renders.made if n.endswith(".png")} == CH4_FIGURES
    renders.reset()
    return tmp_path, paths, renders


def _report_body(path: Path) -> str:
    """The report without its run line (the date changes) nor the wall-time line."""
    text = path.read_text()
    return "\n".join(line for line in text.splitlines() if not line.startswith(("adaptarm 0", "_Study wall time")))


def test_a_second_run_with_nothing_new_renders_nothing_and_says_so(first, caplog):
    root, paths, renders = first
    before, report = _digests(root), _report_body(paths["markdown"])
    common._PERFECT_CACHE.clear()  # as in a new process: what is reused comes from disk
    with caplog.at_level(logging.INFO, logger="adaptarm.reports"):
        again = reproduce_thesis(root, sensitivity=False, chapter5=False, overrides=SMALL)
    assert renders.pngs == 0 and renders.scripts == 0 and renders.made == []
    assert _digests(root) == before and _report_body(again["markdown"]) == report
    (line,) = [r.getMessage() for r in caplog.records if r.name == "adaptarm.reports"]
    assert "runs: 3 loaded from the store, 0 computed" in line
    assert "figures: 9 reused, 0 made" in line and "interactive figures: 9 reused, 0 made" in line
    assert "derived numbers: 2 reused, 0 made" in line  # the perfect-tracking integrals, whole and running


def test_a_changed_run_remakes_exactly_its_figures(first):
    root, paths, renders = first
    folder = root / "ch4" / "runs" / "default-sac"
    res = SimulationResult.load(folder)
    res.q = res.q + np.radians(1.0)  # a run stored anew (intact, same key): its trace is another
    res.save(folder)
    before = _digests(root)
    reproduce_thesis(root, sensitivity=False, chapter5=False, overrides=SMALL)
    sac = {f"ch4/figures/sac_{k}" for k in ("tracking", "torque", "estimates")}
    assert sorted(renders.made) == sorted([f"{n}.png" for n in sac] + [f"{n}.plotly.js" for n in sac])
    after = _digests(root)
    changed = {name for name in after if after[name] != before[name]}
    # the torque and estimates panels do not draw q: their PNGs are redrawn yet come out the same bytes
    assert {"ch4/figures/sac_tracking.png", "ch4/figures/sac_tracking.plotly.js"} <= changed <= {
        f"{n}{ext}" for n in sac for ext in (".png", ".plotly.js")}


def test_an_edited_deleted_or_swapped_figure_is_remade_never_served(first):
    root, _, renders = first
    figures = root / "ch4" / "figures"
    original = _digests(root)
    png = figures / "pac_tracking.png"
    png.write_bytes(png.read_bytes()[:100])  # truncated
    (figures / "bac_torque.plotly.js").unlink()
    a, b = figures / "sac_torque.png", figures / "sac_estimates.png"
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)  # swapped
    reproduce_thesis(root, sensitivity=False, chapter5=False, overrides=SMALL)
    assert sorted(renders.made) == sorted(["ch4/figures/pac_tracking.png", "ch4/figures/bac_torque.plotly.js",
                                           "ch4/figures/sac_torque.png", "ch4/figures/sac_estimates.png"])
    assert _digests(root) == original  # remade as they were: the same inputs draw the same bytes


def test_a_changed_setting_remakes_its_chapter_and_its_numbers(first):
    root, _, renders = first
    reproduce_thesis(root, sensitivity=False, chapter5=False, overrides={**SMALL, "p2": 0.196})
    assert {n for n in renders.made if n.endswith(".png")} == CH4_FIGURES  # every run changed
    assert sum(n.startswith("cache/perfect") for n in renders.made) == 2  # the plant changed: its integrals too


def test_the_key_follows_the_version_the_code_and_the_inputs(monkeypatch):
    import adaptarm

    base = artifact_key("figure-png", {"trace": "a"}, ("adaptarm.analysis.plots",))
    assert base == artifact_key("figure-png", {"trace": "a"}, ("adaptarm.analysis.plots",))
    assert base != artifact_key("figure-png", {"trace": "b"}, ("adaptarm.analysis.plots",))
    assert base != artifact_key("figure-plotly", {"trace": "a"}, ("adaptarm.analysis.plots",))
    assert base != artifact_key("figure-png", {"trace": "a"}, ("adaptarm.analysis.plots", "adaptarm.reports.ch5"))
    monkeypatch.setattr(adaptarm, "__version__", "99.0")
    assert base != artifact_key("figure-png", {"trace": "a"}, ("adaptarm.analysis.plots",))
    monkeypatch.undo()
    monkeypatch.setattr(artifacts, "source_digest", lambda modules: "edited")  # a plotting function edited
    assert base != artifact_key("figure-png", {"trace": "a"}, ("adaptarm.analysis.plots",))


def test_cache_reuses_only_what_is_intact(tmp_path):
    cache = ArtifactCache(tmp_path)
    made = []

    def make() -> bytes:
        made.append(1)
        return b"figure"

    cache.file("f/x.png", "figure", "k1", make)
    ArtifactCache(tmp_path).file("f/x.png", "figure", "k1", make)
    assert len(made) == 1  # a new cache object reads the manifest: reused
    ArtifactCache(tmp_path).file("f/x.png", "figure", "k2", make)
    assert len(made) == 2  # another key: made again
    os.remove(tmp_path / "f" / "x.png")
    (tmp_path / "f" / "x.png").mkdir()  # not a regular file: never opened, the cache does not raise on it
    assert not ArtifactCache(tmp_path).intact("f/x.png", "k2")
    with pytest.raises(ParameterError, match="in the way"):
        ArtifactCache(tmp_path).file("f/x.png", "figure", "k2", make)
    assert len(made) == 2  # refused before drawing
    value = cache.numbers("n", "k", lambda: {"a": [1.0, float("nan")]})
    assert value["a"][0] == 1.0 and math.isnan(value["a"][1])
    assert ArtifactCache(tmp_path).numbers("n", "k", lambda: {"a": [2.0]}) == {"a": [1.0, None]}  # NaN kept as null


@pytest.mark.parametrize("content", [b"", b"{", b"[1, 2]", b'{"format": 0, "artifacts": {}}', b"\xff\xfe"])
def test_a_damaged_manifest_is_warned_about_and_everything_is_made_again(tmp_path, content):
    ArtifactCache(tmp_path).file("x.png", "figure", "k", lambda: b"png")
    (tmp_path / "cache" / "artifacts.json").write_bytes(content)
    with pytest.warns(ArtifactWarning, match="artifacts.json"):
        cache = ArtifactCache(tmp_path)
    made = []
    cache.file("x.png", "figure", "k", lambda: made.append(1) or b"png")
    assert made == [1]
    assert json.loads((tmp_path / "cache" / "artifacts.json").read_text())["artifacts"]["x.png"]["key"] == "k"


def test_a_figure_of_a_run_without_a_trace_checksum_is_always_drawn(tmp_path, monkeypatch):
    from adaptarm.reports.store import run_or_load

    outcome = run_or_load(tmp_path, "a", "thesis-ch4", "pac", {"t_final": 0.2}, False)
    assert re.fullmatch(r"[0-9a-f]{64}", outcome.trace_sha256 or "")
    outcome.trace_sha256 = None
    cache, drawn = ArtifactCache(tmp_path), []
    for _ in range(2):
        common.run_figure(cache, "f.png", outcome, "t", lambda: drawn.append(1) or outcome.result.plot("torque"))
    assert len(drawn) == 2
