"""The run store: a stored run is reused only if intact; every fault is warned about and recomputed."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from adaptarm.reports.reproduce import reproduce_thesis
from adaptarm.reports.store import StoreWarning, run_or_load

SHORT = {"t_final": 1.0}


def _store(root, label="a", controller="pac", overrides=SHORT, resume=True):
    return run_or_load(root, label, "thesis-ch4", controller, dict(overrides), resume)


@pytest.fixture()
def stored(tmp_path):
    first = _store(tmp_path)
    assert not first.loaded
    return tmp_path, first


def test_an_intact_run_is_loaded_without_a_warning(stored, recwarn):
    root, first = stored
    again = _store(root)
    assert again.loaded and not [w for w in recwarn if issubclass(w.category, StoreWarning)]
    assert again.result.metrics == first.result.metrics


def _truncate(folder):
    data = (folder / "trace.parquet").read_bytes()
    (folder / "trace.parquet").write_bytes(data[: len(data) // 2])


def _edit(folder):
    data = bytearray((folder / "trace.parquet").read_bytes())
    data[len(data) // 3] ^= 0xFF
    (folder / "trace.parquet").write_bytes(bytes(data))


FAULTS = {
    "truncated trace": (_truncate, "checksum"),
    "edited trace": (_edit, "checksum"),
    "trace deleted, summary kept": (lambda f: (f / "trace.parquet").unlink(), "missing"),
    "summary deleted, trace kept": (lambda f: (f / "summary.json").unlink(), "without its summary"),
    "empty summary": (lambda f: (f / "summary.json").write_text(""), "empty"),
    "garbage summary": (lambda f: (f / "summary.json").write_bytes(b"\x00\xffgarbage{"), "summary.json"),
    "summary not an object": (lambda f: (f / "summary.json").write_text("[1, 2]"), "not a JSON object"),
    "summary without checksum": (
        lambda f: (f / "summary.json").write_text(json.dumps(
            {k: v for k, v in json.loads((f / "summary.json").read_text()).items() if k != "trace_sha256"})),
        "no trace checksum"),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_each_fault_is_detected_warned_and_recomputed(stored, fault):
    root, first = stored
    damage, says = FAULTS[fault]
    damage(root / "runs" / "a")
    with pytest.warns(StoreWarning, match=re.escape(says)):
        again = _store(root)
    assert not again.loaded
    assert again.result.metrics == first.result.metrics
    assert _store(root).loaded  # and stored intact again


def test_traces_swapped_between_two_runs_are_detected(tmp_path):
    a = _store(tmp_path, "a", "pac")
    b = _store(tmp_path, "b", "bac")
    ta, tb = tmp_path / "runs" / "a" / "trace.parquet", tmp_path / "runs" / "b" / "trace.parquet"
    tmp = tmp_path / "t"
    shutil.move(ta, tmp)
    shutil.move(tb, ta)
    shutil.move(tmp, tb)
    with pytest.warns(StoreWarning, match="checksum"):
        again_a = _store(tmp_path, "a", "pac")
    with pytest.warns(StoreWarning, match="checksum"):
        again_b = _store(tmp_path, "b", "bac")
    assert again_a.result.metrics == a.result.metrics and again_b.result.metrics == b.result.metrics


def test_whole_run_folders_swapped_are_detected(tmp_path):
    a = _store(tmp_path, "a", "pac")
    _store(tmp_path, "b", "pac", {"t_final": 0.5})
    fa, fb = tmp_path / "runs" / "a", tmp_path / "runs" / "b"
    shutil.move(fa, tmp_path / "x")
    shutil.move(fb, fa)
    shutil.move(tmp_path / "x", fb)
    with pytest.warns(StoreWarning, match="other settings"):
        again = _store(tmp_path, "a", "pac")
    assert again.result.metrics == a.result.metrics


def _table_4_1(md: str) -> str:
    start = md.index("## Table 4.1")
    return md[start: md.index("### The thesis's torque rows")]


def test_a_report_after_cache_faults_equals_an_uninterrupted_one(tmp_path):
    overrides = {"t_final": 1.0}
    clean = reproduce_thesis(tmp_path / "clean", sensitivity=False, chapter5=False, overrides=overrides)
    damaged_root = tmp_path / "damaged"
    reproduce_thesis(damaged_root, sensitivity=False, chapter5=False, overrides=overrides)
    _truncate(damaged_root / "ch4" / "runs" / "default-sac")
    (damaged_root / "ch4" / "runs" / "default-bac" / "summary.json").write_text("{")
    with pytest.warns(StoreWarning):
        again = reproduce_thesis(damaged_root, sensitivity=False, chapter5=False, overrides=overrides)
    assert _table_4_1(again["markdown"].read_text()) == _table_4_1(clean["markdown"].read_text())
    values = [json.loads((damaged_root / "ch4" / "runs" / f"default-{c}" / "summary.json").read_text())["metrics"]["ise"]
              for c in ("sac", "bac", "pac")]
    assert np.all(np.isfinite(values))


def test_a_trace_beside_a_divergence_record_is_recomputed(stored):
    root, first = stored
    summary = root / "runs" / "a" / "summary.json"
    record = json.loads(summary.read_text())
    summary.write_text(json.dumps({k: record[k] for k in ("scenario", "controller", "settings_hash")}
                                  | {"diverged": True, "message": "an old divergence"}))
    with pytest.warns(StoreWarning, match="beside a record of divergence"):
        again = _store(root)
    assert again.result is not None and again.result.metrics == first.result.metrics


def test_a_folder_in_the_way_is_a_clean_error_before_the_run(tmp_path):
    from adaptarm.errors import ParameterError

    (tmp_path / "runs" / "a" / "summary.json").mkdir(parents=True)
    with pytest.warns(StoreWarning), pytest.raises(ParameterError, match="in the way"):
        _store(tmp_path)
