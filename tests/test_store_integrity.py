"""The run store cannot serve a stale run, and never hangs or raises on a bad file.

A stored run is keyed by its settings, the content of every input file that decides it (the fitted
hardware effects of the QArm's ``hardware`` fidelity, a URDF arm's file) and the adaptarm version:
when any of them changes the run is recomputed with a warning saying why.  A stored file that is not a
regular file (a FIFO, a link to ``/dev/zero``), nested too deep or not UTF-8 is warned about and the
run recomputed, never opened in a way that blocks.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import sys
import threading

import pytest

from adaptarm.reports.store import StoreWarning, input_files, run_or_load

SHORT = {"t_final": 0.4}


def _finishes(fn, deadline_s=300.0):
    """``fn()`` in a thread, joined with a generous deadline: a store that hangs fails the test instead of
    hanging the suite.  Returns ``(result, warnings)``."""
    import warnings

    box: dict = {}

    def target() -> None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                box["value"] = fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised below in the test's thread
                box["error"] = exc
        box["warnings"] = [w for w in caught if issubclass(w.category, StoreWarning)]

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(deadline_s)
    assert not thread.is_alive(), "the run store hung"
    if "error" in box:
        raise box["error"]
    return box["value"], box["warnings"]


# -- stale runs: the key holds the input files' content and the version --------------------------------


@pytest.fixture()
def fit_copy(tmp_path, monkeypatch):
    """The QArm's fitted hardware effects, as a copy the test may edit."""
    from adaptarm.scenarios import qarm_ch5

    copy = tmp_path / "fit" / "qarm_hardware_fit.json"
    copy.parent.mkdir()
    shutil.copy(qarm_ch5.HARDWARE_FIT_PATH, copy)
    monkeypatch.setattr(qarm_ch5, "HARDWARE_FIT_PATH", copy)
    return copy


def _edit_fit(path, **settings):
    fit = json.loads(path.read_text())
    fit["settings"].update(settings)
    path.write_text(json.dumps(fit, indent=2))


def test_a_changed_hardware_fit_makes_a_stored_hardware_run_stale(tmp_path, fit_copy):
    root = tmp_path / "study"
    overrides = {**SHORT, "fidelity": "hardware"}
    first = run_or_load(root, "hw", "qarm-deficiency60", "pac", dict(overrides), True)
    assert not first.loaded and first.result is not None
    summary = json.loads((root / "runs" / "hw" / "summary.json").read_text())
    assert summary["inputs"]["hardware_fit"]["file"] == "qarm_hardware_fit.json" and summary["run_key"]
    assert run_or_load(root, "hw", "qarm-deficiency60", "pac", dict(overrides), True).loaded  # unchanged: reused
    _edit_fit(fit_copy, m_L=0.55)  # a heavier end load: another plant
    with pytest.warns(StoreWarning, match=r"runs/hw: its input file qarm_hardware_fit\.json \(hardware_fit\) changed"):
        again = run_or_load(root, "hw", "qarm-deficiency60", "pac", dict(overrides), True)
    assert not again.loaded
    assert again.result.metrics.to_dict() != first.result.metrics.to_dict()  # recomputed on the new fit
    fresh = run_or_load(tmp_path / "fresh", "hw", "qarm-deficiency60", "pac", dict(overrides), True)
    assert again.result.metrics.to_dict() == fresh.result.metrics.to_dict()
    assert run_or_load(root, "hw", "qarm-deficiency60", "pac", dict(overrides), True).loaded


def test_a_run_that_does_not_read_the_fit_is_not_made_stale_by_it(tmp_path, fit_copy, recwarn):
    root = tmp_path / "study"
    overrides = {**SHORT, "fidelity": "motor"}
    run_or_load(root, "m", "qarm-deficiency60", "pac", dict(overrides), True)
    _edit_fit(fit_copy, m_L=0.55)
    assert run_or_load(root, "m", "qarm-deficiency60", "pac", dict(overrides), True).loaded
    assert not [w for w in recwarn if issubclass(w.category, StoreWarning)]


def test_an_edited_urdf_makes_a_stored_run_on_its_arm_stale(tmp_path):
    pytest.importorskip("pinocchio")
    from adaptarm.models.urdf import shipped_urdf

    arm = tmp_path / "arm.urdf"
    shutil.copy(shipped_urdf("two_link"), arm)
    name = f"urdf:{arm}"
    first = run_or_load(tmp_path / "s", "a", name, "pac", dict(SHORT), True)
    text = arm.read_text()
    assert '<mass value="2.0"/>' in text
    arm.write_text(text.replace('<mass value="2.0"/>', '<mass value="3.0"/>'))
    with pytest.warns(StoreWarning, match=r"input file arm\.urdf \(urdf\) changed"):
        again = run_or_load(tmp_path / "s", "a", name, "pac", dict(SHORT), True)
    assert not again.loaded and again.result.metrics.to_dict() != first.result.metrics.to_dict()


def test_a_run_stored_by_another_adaptarm_version_is_recomputed(tmp_path, monkeypatch):
    import adaptarm

    run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True)
    monkeypatch.setattr(adaptarm, "__version__", "99.0.0")
    with pytest.warns(StoreWarning, match=r"stored by adaptarm .*, this is 99\.0\.0"):
        again = run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True)
    assert not again.loaded
    assert run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True).loaded


def test_a_run_stored_without_a_run_key_is_recomputed(tmp_path):
    run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True)
    path = tmp_path / "runs" / "a" / "summary.json"
    old = {k: v for k, v in json.loads(path.read_text()).items() if k != "run_key"}
    path.write_text(json.dumps(old))
    with pytest.warns(StoreWarning, match="older adaptarm"):
        assert not run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True).loaded


def test_input_files_name_the_files_that_decide_a_run():
    from adaptarm.scenarios import get_scenario, qarm_ch5

    q60 = get_scenario("qarm-deficiency60")
    assert input_files(q60, q60.settings({"fidelity": "hardware"})) == {"hardware_fit": qarm_ch5.HARDWARE_FIT_PATH}
    assert input_files(q60, q60.settings({"fidelity": "limits"})) == {}
    assert input_files(q60, [{"fidelity": "motor"}, {"fidelity": "hardware"}]) == {"hardware_fit": qarm_ch5.HARDWARE_FIT_PATH}
    assert input_files(get_scenario("thesis-ch4"), None) == {}


# -- bad files in the store: warn and recompute, never hang ----------------------------------------------


def _fifo(path):
    path.unlink()
    os.mkfifo(path)


def _to_dev_zero(path):
    path.unlink()
    path.symlink_to("/dev/zero")


def _deep(path):
    path.write_text("[" * 100_000 + "]" * 100_000)


def _deep_object(path):
    path.write_text('{"a":' * 100_000 + "1" + "}" * 100_000)


def _latin1(path):
    path.write_bytes(json.dumps({"controller": "pac", "note": "caf\u00e9"}, ensure_ascii=False).encode("latin-1"))


BAD_FILES = {
    "trace is a FIFO": ("trace.parquet", _fifo, "trace.parquet is a FIFO"),
    "trace links to /dev/zero": ("trace.parquet", _to_dev_zero, "trace.parquet is a character device"),
    "summary is a FIFO": ("summary.json", _fifo, "summary.json is a FIFO"),
    "summary links to /dev/zero": ("summary.json", _to_dev_zero, "summary.json is a character device"),
    "summary nested 100000 deep (arrays)": ("summary.json", _deep, "nested too deep"),
    "summary nested 100000 deep (objects)": ("summary.json", _deep_object, "nested too deep"),
    "summary not UTF-8": ("summary.json", _latin1, "not UTF-8"),
}


@pytest.mark.skipif(sys.platform == "win32", reason="FIFOs and /dev/zero")
@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_bad_stored_file_is_warned_about_and_recomputed_without_hanging(tmp_path, case):
    name, damage, says = BAD_FILES[case]
    first = run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True)
    damage(tmp_path / "runs" / "a" / name)
    again, caught = _finishes(lambda: run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True))
    assert not again.loaded and again.result.metrics.to_dict() == first.result.metrics.to_dict()
    assert any(says in str(w.message) for w in caught), [str(w.message) for w in caught]
    for fname in ("summary.json", "trace.parquet"):  # replaced by regular files again
        assert (tmp_path / "runs" / "a" / fname).is_file() and not (tmp_path / "runs" / "a" / fname).is_symlink()
    assert run_or_load(tmp_path, "a", "thesis-ch4", "pac", dict(SHORT), True).loaded


@pytest.mark.slow  # three campaigns with their reports (about 40 s); run_or_load's own test above is fast
def test_a_resumed_campaign_after_the_fit_changed_recomputes_instead_of_serving_stale_runs(
        tmp_path, fit_copy, monkeypatch, capsys):
    from rich.console import Console

    from adaptarm import cli

    buf = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=buf, width=10_000, soft_wrap=True, color_system=None,
                                                    emoji=False, highlight=False))

    def campaign(out):
        code = cli.main(["campaign", "thesis-ch5", "--fidelity", "hardware", "--out", str(out), "--set", "t_final=0.4",
                         "--skip-sensitivity", "--json"])
        assert code == 0, buf.getvalue()
        return {(c["case"], c["controller"]): c["metrics"]["ise"] for c in json.loads(capsys.readouterr().out)["cases"]}

    before = campaign(tmp_path / "c")
    _edit_fit(fit_copy, m_L=0.55)
    buf.truncate(0)
    resumed = campaign(tmp_path / "c")
    stale = [line for line in buf.getvalue().splitlines() if "qarm_hardware_fit.json (hardware_fit) changed" in line]
    assert len(stale) == len(before) == 15  # every stored run said why it is recomputed
    assert resumed == campaign(tmp_path / "fresh") and resumed != before
