"""Metrics over a window (setting ``metrics_from``, issue 21 item 7): the figures against a hand
computation, against the loop's own running sums, in summary.json and the sweep table, the step-fault
example, and bad windows refused naming the setting."""

from __future__ import annotations

import json
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.analysis.metrics import window_metrics
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario
from adaptarm.simulation import SimulationResult
from adaptarm.sweeps import load_runs, parse_spec, run_sweep

EXAMPLES = Path(adaptarm.__file__).resolve().parents[2] / "examples"
CH4 = get_scenario("thesis-ch4")


def known_trace(mode: str = "sampled", record_every: int = 1) -> SimulationResult:
    """Five samples 0.5 s apart with round numbers, so that every figure can be worked out by hand."""
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    e = np.array([[3.0, 0.0], [1.0, 0.0], [2.0, 1.0], [-4.0, 1.0], [1.0, -1.0]])  # rad
    tau = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 2.0], [4.0, 2.0], [5.0, 7.0]])  # N m
    zeros = np.zeros_like(e)
    return SimulationResult(
        t=t, q=-e, dq=zeros, qd=zeros, dqd=zeros, e=e, r=zeros, tau=tau, tau_applied=0.5 * tau, delta=zeros - 0.5,
        phi_hat=np.zeros((5, 0)), delta_hat=zeros, bound_hits=zeros,
        meta={"mode": mode, "options": {"mode": mode, "record_every": record_every, "rate_hz": 2.0}},
    )


def test_a_window_equals_the_hand_computation_on_a_known_trace():
    # window from 0.7 s: the samples at 1.0, 1.5 and 2.0 s, e1 = 2, -4, 1 rad and e2 = 1, 1, -1 rad
    m = window_metrics(known_trace(), 0.7)
    assert m.duration == 1.0
    assert m.ise == pytest.approx([0.5 * (4 + 16) / 2 + 0.5 * (16 + 1) / 2, 0.5 * 1 + 0.5 * 1], abs=1e-12)  # 9.25, 1
    assert m.ist == pytest.approx([0.5 * 9 + 0.5 * 16, 0.5 * 4 + 0.5 * 4], abs=1e-12)  # held: the last sample is not
    assert m.ist_applied == pytest.approx([0.25 * 12.5, 0.25 * 4.0], abs=1e-12)
    assert m.max_error_deg == pytest.approx([np.degrees(4.0), np.degrees(1.0)], rel=1e-12)
    assert m.rms_error_deg == pytest.approx([np.degrees(np.sqrt(9.25)), np.degrees(1.0)], rel=1e-12)
    norms = [np.sqrt(5.0), np.sqrt(17.0), np.sqrt(2.0)]
    assert m.average_error_deg == pytest.approx(np.degrees(0.25 * (norms[0] + norms[1]) + 0.25 * (norms[1] + norms[2])),
                                                rel=1e-12)
    assert m.rms_norm_error_deg == pytest.approx(np.degrees(np.sqrt(9.25 + 1.0)), rel=1e-12)
    # continuous mode integrates the torque by the trapezoidal rule instead of holding it
    c = window_metrics(known_trace("continuous"), 0.7)
    assert c.ist[0] == pytest.approx(0.5 * (9 + 16) / 2 + 0.5 * (16 + 25) / 2, abs=1e-12)
    # a start on a sample (to round-off) keeps that sample; just after it, the window starts at the next one
    assert window_metrics(known_trace(), 1.0 - 1e-12).duration == 1.0
    assert window_metrics(known_trace(), 1.0 + 1e-6).duration == 0.5


def test_windows_that_cannot_be_computed_are_refused_naming_the_setting():
    with pytest.raises(ParameterError, match="holds 1 recorded sample") as info:
        window_metrics(known_trace(), 1.6)
    assert info.value.parameter == "metrics_from"
    with pytest.raises(ParameterError, match="record_every = 2 keeps every 2th sample"):
        window_metrics(known_trace(record_every=2), 0.5)
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(ParameterError, match="must be a finite time >= 0"):
            window_metrics(known_trace(), bad)


@pytest.fixture(scope="module")
def fault_run() -> SimulationResult:
    settings = CH4.settings({"t_final": 3.0, "delta": 0.0, "delta_min": -0.95, "delta_max": 0.2, "t_fault": 1.2345,
                             "delta_after": -0.6, "metrics_from": "t_fault"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return CH4.run(settings, "pac")


def test_a_window_from_t_fault_starts_at_the_first_faulty_sample_and_matches_the_loops_sums(fault_run):
    window = fault_run.summary()["metrics_window"]
    assert window["from"] == "t_fault" and window["start"] == 1.2345
    assert window["first_sample"] == pytest.approx(1.235, abs=1e-12) and window["end"] == pytest.approx(3.0, abs=1e-12)
    first = int(np.flatnonzero(fault_run.t >= 1.2345)[0])
    assert np.all(fault_run.delta[first] == -0.6) and np.all(fault_run.delta[first - 1] == 0.0)
    # the integrals equal the loop's running sums at the end minus at the window's first sample
    for name in ("ise", "ist", "ist_applied"):
        expected = fault_run.running[name][-1] - fault_run.running[name][first]
        np.testing.assert_allclose(window["metrics"][name], expected, rtol=1e-9, atol=1e-15, err_msg=name)
    # the whole run's peak is the start error (28.66 deg per joint); the window's is the fault's, far smaller
    full, after = fault_run.metrics.max_error_deg, window["metrics"]["max_error_deg"]
    assert full == pytest.approx([28.66, 28.65], abs=0.02)
    assert all(0.0 < a < 0.5 * f for a, f in zip(after, full, strict=True))
    assert after == pytest.approx(np.degrees(np.max(np.abs(fault_run.e[first:]), axis=0)).tolist(), rel=1e-12)


def test_run_records_the_window_in_summary_json(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "thesis-ch4", "--controller", "bac", "--set", "t_final=1", "--set", "metrics_from=0.5",
                 "--out", str(out)])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "from t = 0.5 s (metrics_from = 0.5): max error" in " ".join(printed.out.split())
    summary = json.loads((out / "summary.json").read_text())
    window = summary["metrics_window"]
    assert window["from"] == 0.5 and window["first_sample"] == 0.5 and window["metrics"]["duration"] == pytest.approx(0.5)
    loaded = SimulationResult.load(out)
    again = loaded.summary()["metrics_window"]["metrics"]  # the same from the saved trace (to summation order)
    for name, value in window["metrics"].items():
        np.testing.assert_allclose(again[name], value, rtol=1e-12, err_msg=name)


def test_the_step_fault_examples_windowed_peak_differs_between_runs(tmp_path):
    data = tomllib.loads((EXAMPLES / "step-fault.toml").read_text())
    assert data["settings"]["metrics_from"] == "t_fault" and data["metric"] == "window_max_error_deg"
    spec = parse_spec({**data, "controllers": ["bac", "pac"], "draws": 3, "chunk_size": 6})  # 6 of the 120 BAC/PAC runs
    run_sweep(spec, tmp_path / "sweep", workers=1)
    df = load_runs(tmp_path / "sweep")
    assert len(df) == 6 and not df["diverged"].any() and (df["error"] == "").all()
    np.testing.assert_allclose(df["window_start"], df["t_fault"], rtol=0, atol=0)
    # over the whole run every row's peak is the start error; from the fault on, each run has its own
    for j in (1, 2):
        assert df[f"max_error_deg{j}"].max() - df[f"max_error_deg{j}"].min() < 0.01  # BAC and PAC: 28.668, 28.671
        window = df[f"window_max_error_deg{j}"]
        assert window.round(6).nunique() == 6 and (window < 0.5 * df[f"max_error_deg{j}"]).all()
        assert window.max() / window.min() > 1.2  # not just round-off apart


BAD_WINDOWS = [
    (["metrics_from=-1"], "must be a time [s] >= 0 or 't_fault', got -1"),
    (["metrics_from=NaN"], "got nan"),
    (["metrics_from=2"], "must lie in [0, t_final - 1/rate_hz] = [0, 0.999] s"),
    (["metrics_from=1"], "must lie in [0, t_final - 1/rate_hz]"),
    (["metrics_from=t_fault"], "'t_fault' needs a step fault"),
    (["metrics_from=t_fault", "t_fault=1", "delta_after=-0.5"], "got 't_fault' (= 1 s)"),
    (["metrics_from=0.5", "record_every=10"], "record_every = 10 keeps every 10th sample"),
    (["metrics_from=0.5", "mode=continuous", "record_dt=0.01"], "record_dt = 0.01 s is longer"),
    (["metrics_from=soon"], "got 'soon'"),
]


@pytest.mark.parametrize(("sets", "says"), BAD_WINDOWS)
def test_a_bad_window_exits_2_naming_the_key(capsys, sets, says):
    argv = ["run", "thesis-ch4", "--controller", "pac", "--set", "t_final=1"]
    for item in sets:
        argv += ["--set", item]
    assert main(argv) == 2
    err = " ".join(capsys.readouterr().err.split())  # the console wraps long lines
    assert "metrics_from:" in err and says in err and "Traceback" not in err


@pytest.mark.parametrize(("value", "says"), [("nan", "got nan"), ("-2.0", "got -2"), ("25.0", "[0, 19.999] s")])
def test_a_bad_window_in_a_sweep_exits_2_naming_the_key(tmp_path, capsys, value, says):
    text = (EXAMPLES / "step-fault.toml").read_text().replace('metrics_from = "t_fault"', f"metrics_from = {value}")
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--workers", "1"]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "metrics_from:" in err and says in err and "Traceback" not in err
    assert not (tmp_path / "o" / "runs.parquet").exists()
