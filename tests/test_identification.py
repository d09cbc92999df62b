"""Identification from logs (issue 9, item 2) and logs imported from CSV and MATLAB files."""

from __future__ import annotations

import copy
import json
from functools import lru_cache

import numpy as np
import pandas as pd
import pytest
import scipy.io

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware.log import load_log, read_log_table
from adaptarm.identification import identify
from adaptarm.logs import import_log, read_log
from adaptarm.scenarios import get_scenario

from .support_logs import GAPS, exciting_pd_logs, sim_hw_log

# an exciting motion: large amplitudes, both joints, computed torque on the ideal actuator
EXCITING = {"t_final": 60.0, "amplitude_deg": [40.0, 50.0], "omega": 1.3, "fidelity": "friction",
            "delta": [-0.6, -0.3], "delta_max": -0.2}


@lru_cache(maxsize=1)
def _exciting_run():
    sc = get_scenario("qarm-deficiency60")
    s = sc.settings(EXCITING)
    return sc.run(s, "ct"), sc.build(s, "ct").model


def _measured(res, seed: int, speed_noise: float = 0.0):
    """The run as sensors would see it: a 4096-count encoder, noise on the current (0.1 N m, a few tens of mA) and, if
    asked, on the speed, from one seed."""
    rng = np.random.default_rng(seed)
    out = copy.copy(res)
    step = 2 * np.pi / 4096
    out.q = np.round(res.q / step) * step
    out.tau_applied = res.tau_applied + rng.normal(scale=0.1, size=res.tau_applied.shape)
    out.dq = res.dq + rng.normal(scale=speed_noise, size=res.dq.shape) if speed_noise else res.dq
    return out


def test_identification_recovers_a_simulated_arm_within_its_intervals():
    """Over 8 noise seeds, the plant's true values lie inside the reported 95 % intervals about 95 % of
    the time (at least 85 % of the 88 intervals of the 9 parameters and 2 effectivenesses), and every estimate
    lies within 4 of its standard deviations."""
    res, plant = _exciting_run()
    covered, total = 0, 0
    lam_true = np.array([0.4, 0.7])
    for seed in range(8):
        fit = identify(_measured(res, seed=seed), plant, confidence=0.95)
        truth = np.concatenate((fit.nominal, lam_true))  # the plant's true values
        low = np.concatenate((fit.ci_low, fit.effectiveness_ci[:, 0]))
        high = np.concatenate((fit.ci_high, fit.effectiveness_ci[:, 1]))
        covered += int(np.sum((low <= truth) & (truth <= high)))
        total += truth.shape[0]
        sigma = np.concatenate((fit.std, (fit.effectiveness_ci[:, 1] - fit.effectiveness_ci[:, 0]) / (2 * 1.96)))
        assert np.all(np.abs(np.concatenate((fit.estimate, fit.effectiveness)) - truth) < 4 * sigma), seed
    assert covered >= 0.85 * total, f"{covered} of {total}"
    assert fit.names[1] == "I2L + 0.01818 m3 + jr2" and "I3L + I4L" in fit.names[3]  # the base combinations
    assert np.all(fit.ci_high - fit.ci_low < 0.5 * np.abs(fit.nominal) + 0.02)  # informative intervals
    assert fit.condition_number < 100 and np.all(fit.residual_rms < 0.05)
    np.testing.assert_allclose(fit.effectiveness, [0.4, 0.7], rtol=5e-3)


def test_slow_rows_are_left_out_because_the_coulomb_column_is_wrong_there():
    res, plant = _exciting_run()
    kept, every = identify(_measured(res, 0), plant), identify(_measured(res, 0), plant, min_speed=0.0)
    assert every.rows > kept.rows and every.settings["min_speed"] == 0.0
    bc = [i for i, name in enumerate(kept.names) if name.startswith("bc")]
    err_kept = np.abs(kept.estimate[bc] - kept.nominal[bc]) / kept.std[bc]
    err_every = np.abs(every.estimate[bc] - every.nominal[bc]) / every.std[bc]
    assert np.max(err_every) > 3.0 > np.max(err_kept)  # the slow rows bias the Coulomb levels


def test_fitting_the_commanded_torque_divides_the_parameters_by_the_effectiveness():
    """tau = Lambda^-1 (Y phi + F): with one effectiveness for both joints the fitted parameters are
    phi / lambda, and the fit says so."""
    sc = get_scenario("qarm-deficiency60")
    s = sc.settings({**EXCITING, "delta": -0.6, "delta_max": -0.4, "t_final": 40.0})
    res, plant = sc.run(s, "ct"), sc.build(s, "ct").model
    res.tau_applied = np.full_like(res.tau_applied, np.nan)  # an imported log with no delivered torque
    fit = identify(res, plant)
    assert fit.settings["torque"] == "commanded" and fit.effectiveness is None
    assert any("divided by the joint's effectiveness" in note for note in fit.notes)
    inertial = [0, 1, 2]
    np.testing.assert_allclose(fit.estimate[inertial], fit.nominal[inertial] / 0.4, rtol=0.01)


def test_a_log_that_cannot_identify_is_refused_naming_why():
    res, plant = _exciting_run()
    short = res.truncate(1.0)
    with pytest.raises(ParameterError, match="too few"):
        identify(short, plant)
    with pytest.raises(ParameterError, match="cutoff_hz"):
        identify(res, plant, cutoff_hz=300.0)
    with pytest.raises(ParameterError, match="min_speed"):
        identify(res, plant, min_speed=-1.0)
    still = copy.copy(res)
    still.q = np.column_stack((res.q[:, 0], np.zeros(res.q.shape[0])))  # the elbow never moves
    still.dq = np.column_stack((res.dq[:, 0], np.zeros(res.q.shape[0])))
    with pytest.raises(ParameterError, match="excite|too few"):
        identify(still, plant, min_speed=0.0)


# -- logs from elsewhere --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def hw_log(tmp_path_factory):
    return sim_hw_log(tmp_path_factory.mktemp("hw"), "pac")


def _full_map(info, columns):
    cfg = info["config"]
    return {"scenario": cfg["scenario"], "controller": cfg["controller"], "settings": cfg["settings"], "columns": columns}


SIGNALS = ("t", "q", "dq", "qd", "dqd", "e", "r", "tau", "tau_applied", "delta", "phi_hat", "delta_hat", "bound_hits",
           "duty")


def _same(a, b):
    for name in SIGNALS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    for group in ("stage_flags", "stage_outputs", "states"):
        ga, gb = getattr(a, group), getattr(b, group)
        assert ga.keys() == gb.keys() and all(np.array_equal(ga[k], gb[k], equal_nan=True) for k in ga), group


def test_csv_and_mat_files_with_a_column_map_give_the_native_log(hw_log, tmp_path):
    info, table = read_log_table(hw_log)
    df = table.to_pandas()
    native = load_log(hw_log)
    cols = info["columns"]
    renamed = {c: f"sig_{c}" for c in cols}  # a lab's own names
    df.rename(columns=renamed).to_csv(tmp_path / "run.csv", index=False)
    csv = import_log(tmp_path / "run.csv", _full_map(info, renamed))
    _same(native, csv)
    assert csv.meta["import"]["format"] == "csv" and csv.meta["import"]["filled"] == {}
    # Simulink "To File": one matrix, time in row 1 and a row per signal
    scipy.io.savemat(tmp_path / "tofile.mat", {"ans": np.vstack([df[c].to_numpy() for c in cols])})
    mat = import_log(tmp_path / "tofile.mat", _full_map(info, {c: f"ans({i + 1},:)" for i, c in enumerate(cols)}))
    _same(native, mat)
    # "To Workspace", Structure With Time: a struct with time and signals.values (one column per signal)
    values = np.column_stack([df[c].to_numpy() for c in cols[1:]])
    scipy.io.savemat(tmp_path / "ws.mat", {"logsout": {"time": df["t"].to_numpy()[:, None],
                                                        "signals": {"values": values, "dimensions": values.shape[1]}}})
    ws_map = {"t": "logsout.time", **{c: f"logsout.signals.values(:,{i})" for i, c in enumerate(cols) if i}}
    _same(native, import_log(tmp_path / "ws.mat", _full_map(info, ws_map)))


def test_a_partial_import_fills_what_it_lacks_and_says_so(hw_log, tmp_path):
    info, table = read_log_table(hw_log)
    df = table.to_pandas()
    deg = np.degrees(df[["q1", "q2"]].to_numpy())
    frame = pd.DataFrame({"time": df["t"], "shoulder_deg": deg[:, 0], "elbow_deg": deg[:, 1], "u1": df["tau1"],
                          "u2": df["tau2"]})
    frame.to_csv(tmp_path / "lab.csv", index=False)
    cmap = _full_map(info, {"t": "time", "q": ["shoulder_deg", "elbow_deg"], "tau": ["u1", "u2"]})
    cmap["scale"] = {"q": np.pi / 180.0}
    log = import_log(tmp_path / "lab.csv", cmap)
    np.testing.assert_allclose(log.q, df[["q1", "q2"]].to_numpy(), rtol=1e-12, atol=1e-15)
    assert set(log.meta["import"]["filled"]) >= {"dq", "qd", "dqd", "delta"}
    assert np.all(np.isnan(log.tau_applied))  # no current in the file: no delivered torque, not zeros


@pytest.mark.parametrize(("change", "named"), [
    ({"columns": {"t": "time", "q": ["a", "missing"], "tau": ["u1", "u2"]}}, "map.columns.q2"),
    ({"columns": {"t": "time", "q": ["a", "b"]}}, "map.columns.tau1"),
    ({"columns": {"t": "time", "q": ["a", "b"], "tau": ["u1", "u2"], "nonsense": "a"}}, "map.columns.nonsense"),
    ({"columns": {"t": "time", "q": ["a", "b"], "tau": ["u1", "u2"]}, "scale": {"dq": 2.0}}, "map.scale.dq"),
    ({"scenario": "no-such-arm"}, "map.scenario"),
    ({"controller": "lqr"}, "map.controller"),
    ({"extra": 1}, "--map"),
])
def test_a_bad_column_map_is_refused_naming_what_is_wrong(tmp_path, change, named):
    t = np.arange(0.0, 1.0, 0.002)
    pd.DataFrame({"time": t, "a": t, "b": t, "u1": t, "u2": t}).to_csv(tmp_path / "x.csv", index=False)
    cmap = {"scenario": "qarm-deficiency60", "controller": "pd",
            "columns": {"t": "time", "q": ["a", "b"], "tau": ["u1", "u2"]}, **change}
    with pytest.raises(ParameterError) as err:
        import_log(tmp_path / "x.csv", cmap)
    assert err.value.parameter == named


def test_a_mat_signal_that_is_not_there_is_named(tmp_path):
    scipy.io.savemat(tmp_path / "x.mat", {"data": np.zeros((3, 50))})
    cmap = {"scenario": "qarm-deficiency60", "controller": "pd",
            "columns": {"t": "data(1,:)", "q1": "data(2,:)", "q2": "data(4,:)", "tau1": "data(2,:)", "tau2": "tau"}}
    with pytest.raises(ParameterError, match="q2.*data\\(4,:\\)"):
        import_log(tmp_path / "x.mat", cmap)


def test_identify_and_its_cli_on_a_hardware_log_and_on_its_mat_import(hw_log, tmp_path, capsys):
    assert main(["identify", str(hw_log), "--json"]) == 0
    native = json.loads(capsys.readouterr().out)
    assert native["settings"]["torque"] == "applied" and len(native["effectiveness"]) == 2
    np.testing.assert_allclose(native["effectiveness"], [0.4, 0.4], rtol=0.01)  # the case's 60 % deficiency
    info, table = read_log_table(hw_log)
    df = table.to_pandas()
    cols = info["columns"]
    scipy.io.savemat(tmp_path / "run.mat", {"ans": np.vstack([df[c].to_numpy() for c in cols])})
    cfg = info["config"]
    lines = [f'scenario = "{cfg["scenario"]}"', f'controller = "{cfg["controller"]}"', "[settings]", "rate_hz = 500.0",
             "[columns]", *(f'{c} = "ans({i + 1},:)"' for i, c in enumerate(cols))]
    (tmp_path / "map.toml").write_text("\n".join(lines) + "\n")
    assert main(["identify", str(tmp_path / "run.mat"), "--map", str(tmp_path / "map.toml"), "--out",
                 str(tmp_path / "fit")]) == 0
    saved = json.loads((tmp_path / "fit" / "identify.json").read_text())
    assert [p["estimate"] for p in saved["parameters"]] == [p["estimate"] for p in native["parameters"]]
    assert (tmp_path / "fit" / "identify.md").read_text().startswith("# Identification")


@pytest.mark.parametrize(("extra", "named"), [
    (["--cutoff-hz", "400"], "--cutoff-hz"), (["--min-speed", "-1"], "--min-speed"), (["--torque", "magic"], "--torque"),
    (["--confidence", "1.5"], "--confidence"), (["--model", "no-such-arm"], "--model"),
    (["--map", "nowhere.toml"], "--map"),
])
def test_bad_identify_options_exit_2_naming_them(hw_log, capsys, extra, named):
    code = main(["identify", str(hw_log), *extra])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err


def test_identify_needs_a_map_for_a_csv_and_a_log_that_exists(tmp_path, capsys):
    (tmp_path / "x.csv").write_text("t,q1\n0,0\n")
    assert main(["identify", str(tmp_path / "x.csv")]) == 2
    assert "--map" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "nothing")]) == 2
    assert "LOG" in capsys.readouterr().err


def test_read_log_reads_a_simulation_trace(tmp_path):
    sc = get_scenario("qarm-deficiency60")
    res = sc.run(sc.settings({"t_final": 1.0}), "pac")
    res.save(tmp_path / "run")
    back = read_log(tmp_path / "run")
    assert np.array_equal(back.q, res.q) and np.array_equal(back.tau_applied, res.tau_applied)


def test_a_hardware_logs_current_is_read_a_sample_late_and_a_trip_row_is_left_out(hw_log):
    log = read_log(hw_log)
    fit = identify(log, _exciting_run()[1], min_speed=0.0)
    assert fit.settings["hold"] == "end" and fit.settings["control_period"] == pytest.approx(0.002)
    tripped = copy.copy(log)
    tripped.tau = log.tau.copy()
    tripped.tau[-1] = np.nan  # the row a supervisor trip logs: a reading, no command
    again = identify(tripped, _exciting_run()[1], min_speed=0.0)
    assert any("trip" in note for note in again.notes) and np.all(np.isfinite(again.estimate))


def test_a_short_log_is_refused_cleanly(hw_log):
    short = read_log(hw_log).truncate(0.05)
    with pytest.raises(ParameterError, match="too few for the filter's edges"):
        identify(short, _exciting_run()[1])


def test_mat_vectors_single_structs_and_logicals_import(tmp_path):
    t = np.arange(0.0, 1.0, 0.002)
    scipy.io.savemat(tmp_path / "x.mat", {"time": t[:, None], "q1": np.sin(t)[:, None], "q2": np.cos(t)[None, :],
                                          "sim": {"signals": {"values": np.column_stack([t, -t])}},
                                          "sat": (t > 0.5)[:, None]})
    cmap = {"scenario": "qarm-deficiency60", "controller": "pd",
            "columns": {"t": "time(:,1)", "q1": "q1(:,1)", "q2": "q2(1,:)", "tau1": "sim.signals(1).values(:,1)",
                        "tau2": "sim.signals.values(:,2)", "saturation1": "sat"}}
    log = import_log(tmp_path / "x.mat", cmap)
    np.testing.assert_allclose(log.q, np.column_stack([np.sin(t), np.cos(t)]))
    np.testing.assert_allclose(log.tau, np.column_stack([t, -t]))
    assert log.stage_flags["saturation"][:, 0].sum() == np.sum(t > 0.5)


def test_a_current_for_an_arm_without_a_motor_is_refused(tmp_path):
    t = np.arange(0.0, 1.0, 0.002)
    pd.DataFrame({"time": t, "a": t, "b": t, "u": t, "i": t}).to_csv(tmp_path / "x.csv", index=False)
    cmap = {"scenario": "qarm-deficiency60", "controller": "pd", "settings": {"fidelity": "friction"},
            "columns": {"t": "time", "q": ["a", "b"], "tau": ["u", "u"], "current": ["i", "i"]}}
    with pytest.raises(ParameterError, match="map.columns.current1.*tau_applied"):
        import_log(tmp_path / "x.csv", cmap)




def test_identify_recovers_the_arm_from_a_pwm_hardware_log(tmp_path, capsys):
    """A `hw run --backend sim` log of the PWM-driven arm: its current is read before each cycle's duty
    goes out, and its back-EMF part follows the speed within the sample.  With both timings right
    (the CLI's default) the base parameters come back to 0.1 %; taking the current as held from its
    stamp instead misses the inertias by about 1 %."""
    sim_hw_log(tmp_path, "pd", duration=30.0, soft_start=1.0, settings="amplitude_deg = [40.0, 50.0]\nomega = 1.3",
               supervisor="speed_limit = 10.0")
    capsys.readouterr()
    assert main(["identify", str(tmp_path / "log"), "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert fit["settings"]["hold"] == "end" and fit["settings"]["back_emf"] == pytest.approx([6.748, 3.374], rel=1e-3)
    inertial = [p for p in fit["parameters"] if p["unit"].startswith("kg")]
    for p in inertial:
        assert p["estimate"] == pytest.approx(p["nominal"], rel=1e-3, abs=1e-5), p["name"]
    sc = get_scenario("qarm-deficiency60")
    plant = sc.build(sc.settings({"amplitude_deg": [40.0, 50.0], "omega": 1.3}), "pd").model
    late = identify(read_log(tmp_path / "log"), plant, hold="start")
    worst = np.max(np.abs(late.estimate[:4] / late.nominal[:4] - 1) * (np.abs(late.nominal[:4]) > 0.01))
    assert worst > 0.005


def test_a_column_mapped_twice_and_a_damaged_mat_are_refused(tmp_path):
    t = np.arange(0.0, 1.0, 0.002)
    pd.DataFrame({"time": t, "a": t, "b": t, "u": t}).to_csv(tmp_path / "x.csv", index=False)
    cmap = {"scenario": "qarm-deficiency60", "controller": "pd",
            "columns": {"t": "time", "q": ["a", "b"], "tau": ["u", "u"], "tau2": "a"}}
    with pytest.raises(ParameterError, match="map.columns.tau2: is mapped twice"):
        import_log(tmp_path / "x.csv", cmap)
    (tmp_path / "bad.mat").write_bytes(b"MATLAB 5.0 MAT-file" + b"\0" * 50)
    cmap["columns"] = {"t": "t", "q1": "a", "q2": "b", "tau1": "u", "tau2": "u"}
    with pytest.raises(ParameterError, match="LOG: .*not a readable .mat file"):
        import_log(tmp_path / "bad.mat", cmap)


def test_a_fit_that_the_model_cannot_explain_says_so(hw_log):
    log = read_log(hw_log)
    wrong = copy.copy(log)
    wrong.q = np.degrees(log.q)  # degrees where radians belong
    wrong.dq = np.degrees(log.dq)
    fit = identify(wrong, _exciting_run()[1], min_speed=0.0)
    assert any("explains the torque poorly" in note for note in fit.notes)


@pytest.fixture(scope="module")
def pd_logs(tmp_path_factory):
    return exciting_pd_logs(tmp_path_factory.mktemp("gaps"))


def test_identify_fits_a_log_with_skipped_cycles_as_the_same_log_without(pd_logs, capsys):
    """A paced run's skipped cycles leave gaps of whole periods in the log's time (24 cycles in 10 gaps
    here).  identify filters and differences each stretch between the gaps on its own and says so; its
    estimates stay within one standard deviation of those from the same run without gaps (filtering
    across the gaps instead puts them 17 to 750 standard deviations off)."""
    even, gaps = pd_logs
    fits = {}
    for name, folder in (("even", even), ("gaps", gaps)):
        assert main(["identify", str(folder), "--json"]) == 0
        fits[name] = json.loads(capsys.readouterr().out)
    a, b = fits["even"], fits["gaps"]
    assert (b["settings"]["skipped_cycles"], b["settings"]["gaps"], b["settings"]["stretches"]) == (24, 10, 11)
    assert a["settings"]["skipped_cycles"] == 0 and not any("skipped" in note for note in a["notes"])
    assert any("24 skipped cycle(s) of 2 ms in 10 gap(s)" in note and "filtered and differenced on its own" in note
               for note in b["notes"])
    for pa, pb in zip(a["parameters"], b["parameters"], strict=True):
        assert abs(pb["estimate"] - pa["estimate"]) <= pa["std"], pa["name"]
        if pa["unit"].startswith("kg"):
            assert pb["estimate"] == pytest.approx(pb["nominal"], rel=1e-3, abs=1e-5), pa["name"]
    np.testing.assert_allclose(b["effectiveness"], a["effectiveness"], rtol=1e-5)
    assert main(["identify", str(gaps)]) == 0
    assert "note: the log has 24 skipped cycle(s)" in capsys.readouterr().out
    # the rows kept: each stretch between the gaps without the filter's edges at its two ends
    log, plant = read_log(gaps), get_scenario("qarm-deficiency60").build(
        get_scenario("qarm-deficiency60").settings({"amplitude_deg": [40.0, 50.0], "omega": 1.3}), "pd").model
    fit = identify(log, plant, min_speed=0.0)
    edge, step = fit.settings["edge_samples"], fit.settings["decimation"]
    bounds = [0, *(np.flatnonzero(np.diff(np.rint(log.t / 0.002)) > 1) + 1), log.t.shape[0]]
    assert len(bounds) == len(GAPS) + 2
    expected = sum(len(range(edge, stop - start - edge, step)) for start, stop in zip(bounds[:-1], bounds[1:], strict=True))
    assert fit.rows == 2 * expected


def test_a_log_off_its_period_grid_is_refused_and_short_stretches_say_so(pd_logs):
    log = read_log(pd_logs[1])
    plant = _exciting_run()[1]
    uneven = copy.copy(log)
    uneven.t = log.t.copy()
    uneven.t[5000:] += 0.0007  # a step of 1.35 periods: not a skipped cycle
    with pytest.raises(ParameterError, match=r"LOG: its samples are not on a grid of one period .* 1\.35 periods"):
        identify(uneven, plant)
    with pytest.raises(ParameterError, match="no stretch between them is longer than the filter's edges"):
        identify(log, plant, cutoff_hz=0.5)  # edges of 3000 samples: longer than every stretch
