"""Validation of logs against simulation (issue 9, item 3): replays and the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware.log import read_log_table
from adaptarm.laws.controllers import Playback
from adaptarm.logs import read_log
from adaptarm.logs.replay import replay, replay_basis
from adaptarm.models import two_link_imi
from adaptarm.reports.validation import fit_percent, validate_log
from adaptarm.scenarios import get_scenario
from adaptarm.trajectories import SampledTrajectory, SmoothSine

from .support_logs import GAPS, exciting_pd_logs, sim_hw_log


@pytest.fixture(scope="module")
def hw_log(tmp_path_factory):
    return sim_hw_log(tmp_path_factory.mktemp("hw"), "bac")


@pytest.fixture(scope="module")
def sim_trace(tmp_path_factory):
    sc = get_scenario("qarm-deficiency60")
    res = sc.run(sc.settings({"t_final": 3.0, "fidelity": "sensing"}), "pac")
    folder = tmp_path_factory.mktemp("sim") / "run"
    res.save(folder)
    return folder, res


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_a_replay_of_a_simulated_log_through_the_same_plant_reproduces_it_to_round_off(sim_trace, mode):
    folder, original = sim_trace
    log = read_log(folder)
    again = replay(log, replay_basis(log), mode)
    assert again.meta["engine"] == "compiled"
    np.testing.assert_allclose(again.q, original.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(again.tau_applied, original.tau_applied, rtol=0, atol=1e-9)
    if mode == "open":
        assert np.array_equal(again.tau, original.tau)  # the logged torque, played back


def test_a_replay_of_a_hardware_log_starts_as_the_run_did(hw_log):
    """The sim backend's run, replayed on the scenario it ran: its soft-started reference and first state
    give the same trajectory to round-off, closed- and open-loop."""
    log = read_log(hw_log)
    basis = replay_basis(log)
    assert "soft-started" in basis.reference_kind
    for mode in ("closed", "open"):
        again = replay(log, basis, mode)
        np.testing.assert_allclose(again.q, log.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(again.qd, log.qd, rtol=0, atol=1e-12)


def test_a_different_plant_shows_in_the_closed_loop_and_the_open_loop_replay(hw_log):
    log = read_log(hw_log)
    heavier = validate_log(log, overrides={"m_L": 0.3})  # an unmodelled end load in the replays' plant
    for mode in ("closed", "open"):
        angle = [r for r in heavier.differences()[mode] if r["signal"].startswith("angle")]
        assert all(r["rms_difference"] > 1e-3 for r in angle), mode
    same = validate_log(log)
    assert all(r["fit_percent"] > 99.999 for r in same.differences()["closed"] if r["signal"].startswith("angle"))


def test_the_validation_report_and_its_cli(hw_log, tmp_path, capsys):
    assert main(["validate", str(hw_log), "--out", str(tmp_path / "v"), "--set", "m_L=0.1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["settings"]["m_L"] == 0.1 and summary["controller"] == "bac"
    assert [m["run"] for m in summary["metrics"]] == ["log", "closed-loop replay", "open-loop replay"]
    md = (tmp_path / "v" / "validate.md").read_text()
    assert "## Metrics" in md and "open-loop replay" in md and "validate.png" in md
    assert (tmp_path / "v" / "validate.html").read_text().startswith("<!DOCTYPE html>")
    assert (tmp_path / "v" / "validate.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "v" / "validate.json").read_text())["differences"].keys() == {"closed", "open"}


def test_user_text_in_the_html_report_is_shown_never_run(hw_log, tmp_path, capsys):
    import shutil

    tagged = tmp_path / "<img src=x onerror=alert(1)>"  # a folder name is user text like any other
    shutil.copytree(hw_log, tagged)
    assert main(["validate", str(tagged), "--out", str(tmp_path / "v")]) == 0
    html = (tmp_path / "v" / "validate.html").read_text()
    assert "<img src=x" not in html and "&lt;img src=x onerror=alert(1)&gt;" in html
    assert "<img alt=" in html  # the report's own figure is still an image


def test_validate_an_imported_mat_file(hw_log, tmp_path, capsys):
    info, table = read_log_table(hw_log)
    df = table.to_pandas()
    cols = info["columns"]
    scipy.io.savemat(tmp_path / "run.mat", {"ans": np.vstack([df[c].to_numpy() for c in cols])})
    keep = ("t", "q1", "q2", "dq1", "dq2", "qd1", "qd2", "dqd1", "dqd2", "tau1", "tau2", "current1", "current2")
    lines = ['scenario = "qarm-deficiency60"', 'controller = "bac"', "[columns]",
             *(f'{c} = "ans({cols.index(c) + 1},:)"' for c in keep)]
    (tmp_path / "map.toml").write_text("\n".join(lines) + "\n")
    assert main(["validate", str(tmp_path / "run.mat"), "--map", str(tmp_path / "map.toml"), "--out",
                 str(tmp_path / "v"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reference"].startswith("the logged qd, dqd as a table")
    fits = [r["fit_percent"] for r in summary["differences"]["open"] if r["signal"].startswith("angle")]
    assert min(fits) > 99.99  # the same torque into the same plant


@pytest.mark.parametrize(("argv", "named"), [
    (["--against", "no-such-arm"], "scenario"), (["--set", "t_final=9"], "t_final"),
    (["--set", "fidelity=perfect"], "fidelity"), (["--map", "x.toml"], "--map"),
])
def test_bad_validate_options_exit_2_naming_them(hw_log, tmp_path, capsys, argv, named):
    code = main(["validate", str(hw_log), "--out", str(tmp_path / "v"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err


def test_fit_percent_is_matlabs_compare_fit():
    y = np.sin(np.linspace(0, 6, 200))
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-12)
    assert fit_percent(y, y + 0.1 * np.linalg.norm(y - y.mean()) / np.sqrt(200)) == pytest.approx(90.0, rel=1e-9)
    assert np.isnan(fit_percent(np.ones(5), np.ones(5)))


def test_a_sampled_trajectory_returns_its_rows_at_its_instants_and_interpolates_between():
    t = np.arange(0.0, 1.0, 0.01)
    ref = SmoothSine(amplitude=[0.3, 0.2], omega=2.0, c=1.0)
    qd, dqd, ddqd = ref.evaluate_many(t)
    table = SampledTrajectory(t, qd, dqd, ddqd)
    for k in (0, 17, 99):
        got = table.evaluate(k * 0.01)
        assert all(np.array_equal(g, w[k]) for g, w in zip(got, (qd, dqd, ddqd), strict=True))
    mid = table.evaluate(0.175)[0]
    np.testing.assert_allclose(mid, 0.5 * (qd[17] + qd[18]), rtol=1e-12)
    np.testing.assert_allclose(table.evaluate(5.0)[0], qd[-1])  # beyond the end: the last row
    with pytest.raises(ParameterError, match="evenly"):
        SampledTrajectory(np.array([0.0, 0.1, 0.3]), qd[:3], dqd[:3])


def test_the_playback_counter_stays_exact_over_a_million_samples():
    law = Playback(two_link_imi(), np.arange(2_000_000.0).reshape(-1, 2))
    x = law.init()
    for _ in range(3):
        x, _ = law.advance(x, np.zeros(1), 0.001)
    assert law.evaluate(x, 0.0, *[np.zeros(2)] * 5)[0].tolist() == [6.0, 7.0]
    x = np.array([999_999 / 1_000_000])  # the last row, and beyond it stays there
    assert law.evaluate(x, 0.0, *[np.zeros(2)] * 5)[0].tolist() == [1_999_998.0, 1_999_999.0]
    step = 1.0 / 1_000_000
    acc = 0.0
    for _ in range(1_000_000 - 1):
        acc += step
    assert int(acc * 1_000_000 + 0.5) == 999_999  # rounding to the row survives the accumulated error


def test_a_decimated_trace_replays_closed_loop_at_its_rate_and_refuses_open_loop(tmp_path):
    sc = get_scenario("qarm-deficiency60")
    res = sc.run(sc.settings({"t_final": 2.0, "record_every": 2}), "bac")
    res.save(tmp_path / "run")
    v = validate_log(read_log(tmp_path / "run"))
    assert v.basis.settings.rate_hz == 500.0 and v.basis.settings.record_every == 2
    np.testing.assert_allclose(v.closed.q, res.q, rtol=0, atol=1e-12)
    assert v.open is None and "one sample in 2" in v.failures["open"]


def test_a_continuous_trace_replays_closed_loop_only(tmp_path):
    sc = get_scenario("thesis-ch4")
    res = sc.run(sc.settings({"t_final": 1.0, "mode": "continuous", "engine": "auto", "record_dt": 0.01}), "pac")
    res.save(tmp_path / "run")
    v = validate_log(read_log(tmp_path / "run"))
    assert v.open is None and "sampled mode" in v.failures["open"]
    assert v.closed is not None and np.max(np.abs(v.closed.q - res.q)) < 1e-6


@pytest.fixture(scope="module")
def pd_logs(tmp_path_factory):
    return exciting_pd_logs(tmp_path_factory.mktemp("gaps"))


def test_a_log_with_skipped_cycles_is_replayed_skipping_them(pd_logs):
    """A paced run's skipped cycles: the replays run on the sim backend through the runner, skipping the
    same cycles (the plant holds the last duty over each gap; the law, or the playback of the logged
    torque, acts only at the logged cycles), so a replay of a sim-backend log reproduces it."""
    log = read_log(pd_logs[1])
    basis = replay_basis(log)
    assert basis.skips == GAPS and "24 skipped cycle(s) of 2 ms in 10 gap(s)" in basis.gap_handling()
    assert replay_basis(read_log(pd_logs[0])).gap_handling() is None
    for mode in ("closed", "open"):
        again = replay(log, basis, mode)
        np.testing.assert_array_equal(again.t, log.t)
        for name in ("q", "dq", "qd", "tau", "tau_applied"):
            np.testing.assert_allclose(getattr(again, name), getattr(log, name), rtol=0, atol=1e-9, err_msg=name)
        assert again.meta["skipped_cycles"] == 24


def test_validate_on_a_log_with_skipped_cycles_matches_the_same_log_without(pd_logs, tmp_path, capsys):
    """The metrics of the log and of both replays stay within 1 % of those of the same run without gaps
    (24 of 15001 cycles skipped; the largest difference, 0.4 %, is the peak error's); both replays reproduce
    their log (fit above 99.999 %), and the output and the report say what was done."""
    runs = {}
    for name, folder in zip(("even", "gaps"), pd_logs, strict=True):
        assert main(["validate", str(folder), "--out", str(tmp_path / name), "--json"]) == 0
        runs[name] = json.loads(capsys.readouterr().out)
    even, gaps = runs["even"], runs["gaps"]
    assert even["gaps"] is None and not even["failures"] and not gaps["failures"]
    assert gaps["gaps"]["skipped_cycles"] == 24 and gaps["gaps"]["gaps"] == 10
    for row_even, row_gaps in zip(even["metrics"], gaps["metrics"], strict=True):
        assert row_even["run"] == row_gaps["run"]
        for key, value in row_even.items():
            if key != "run":
                assert row_gaps[key] == pytest.approx(value, rel=0.01), (row_even["run"], key)
    for mode in ("closed", "open"):
        assert all(r["fit_percent"] > 99.999 for r in gaps["differences"][mode] if r["signal"].startswith("angle"))
    assert "Skipped cycles: The log has 24 skipped cycle(s)" in (tmp_path / "gaps" / "validate.md").read_text()
    assert main(["validate", str(pd_logs[1]), "--out", str(tmp_path / "text")]) == 0
    assert "note: the log has 24 skipped cycle(s)" in capsys.readouterr().out


def test_records_with_gaps_but_no_run_behind_them_and_uneven_ones_are_refused(pd_logs, tmp_path, capsys):
    info, table = read_log_table(pd_logs[1])
    df = table.to_pandas()
    df.to_csv(tmp_path / "gaps.csv", index=False)
    keep = ("t", "q1", "q2", "dq1", "dq2", "tau1", "tau2")
    (tmp_path / "map.toml").write_text('scenario = "qarm-deficiency60"\ncontroller = "pd"\n[columns]\n'
                                       + "".join(f'{c} = "{c}"\n' for c in keep))
    assert main(["validate", str(tmp_path / "gaps.csv"), "--map", str(tmp_path / "map.toml"), "--out",
                 str(tmp_path / "v")]) == 2
    err = " ".join(capsys.readouterr().err.split())  # the console wraps at 80 columns
    assert "LOG: its time has 24 skipped cycle(s)" in err and "what ran in the gaps of this record is not known" in err
    log = read_log(pd_logs[0])
    log.t = log.t.copy()
    log.t[7000:] += 0.0011  # 1.55 periods: not a skipped cycle
    with pytest.raises(ParameterError, match=r"not on a grid of one period .* 1\.55 periods"):
        replay_basis(log)
