"""The fit of the hardware effects to the thesis's chapter 5 tables (issue 9, item 4) and the
``hardware`` fidelity level it defines."""

from __future__ import annotations

import json

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.reports import ch5_fit as F
from adaptarm.reports.ch5 import THESIS_TABLES
from adaptarm.scenarios import CASES, get_scenario
from adaptarm.scenarios import qarm_ch5 as Q


def test_each_case_is_its_scenario_on_the_shared_base():
    """A fit runs every case as qarm-deficiency60 with the case's settings: the same effectiveness and the
    same controllers, gains and bounds, as the case's own scenario (PAC's Gamma given as the value its
    default falls back to)."""
    base = get_scenario("qarm-deficiency60")
    for case in CASES:
        own_sc = get_scenario(f"qarm-{case}")
        own, shared = own_sc.settings(), base.settings(F._case_settings(case))
        differ = {k for k, v in shared.model_dump().items() if k != "case" and own.model_dump()[k] != v}
        assert differ <= {"gamma_phi_pac"}, (case, differ)
        for c in F.CONTROLLERS:
            a, b = own_sc.build(own, c), base.build(shared, c)
            assert a.controller.settings() == b.controller.settings(), (case, c)
            assert a.effectiveness.describe() == b.effectiveness.describe(), (case, c)


def test_the_objective_counts_decades_and_a_diverged_run_as_three():
    thesis = np.array([1.0, 10.0, 100.0, 1000.0])
    assert F.objective(thesis, thesis) == 0.0
    assert F.objective(thesis * 10, thesis) == pytest.approx(1.0)
    assert F.objective(thesis / 100, thesis) == pytest.approx(2.0)
    with_nan = np.array([1.0, np.nan, 100.0, 1000.0])
    assert F.objective(with_nan, thesis) == pytest.approx(np.sqrt(9 / 4))


def test_the_thesis_vector_is_tables_5_1_to_5_5_in_order():
    v = F.thesis_vector(tuple(CASES))
    assert v.shape == (60,)
    assert v[0] == THESIS_TABLES["overdrive40"]["sac"][0] and v[-1] == THESIS_TABLES["deficiency80"]["pac"][3]


def test_hardware_settings_switch_each_effect_and_off_is_the_plain_level():
    on = F.hardware_settings({"m_L": 0.2, "coulomb_scale": 2.0, "cutoff_hz": 40.0, "pwm_scale_shoulder": 1.2,
                              "pwm_scale_elbow": 0.8})
    assert on == {"fidelity": "limits", "velocity": "difference", "velocity_cutoff_hz": 40.0, "m_L": 0.2,
                  "plant_error": {"bc2": 1.0, "bc3": 1.0}, "pwm_scale": [1.2, 0.8]}
    off = F.hardware_settings(F.OFF)
    assert off == {"fidelity": "limits", "velocity": "speed", "m_L": 0.0, "pwm_scale": [1.0, 1.0]}
    sc = get_scenario("qarm-deficiency60")
    plain = sc.run(sc.settings({"t_final": 0.5, "fidelity": "limits"}), "bac")
    same = sc.run(sc.settings({"t_final": 0.5, **off}), "bac")
    assert np.array_equal(plain.q, same.q)  # every effect off: the limits level bit for bit


@pytest.fixture()
def fake_fit(tmp_path, monkeypatch):
    path = tmp_path / "qarm_hardware_fit.json"
    fit = {"settings": F.hardware_settings({"m_L": 0.3, "coulomb_scale": 1.5, "cutoff_hz": 30.0,
                                            "pwm_scale_shoulder": 1.1, "pwm_scale_elbow": 0.9})}
    path.write_text(json.dumps(fit))
    monkeypatch.setattr(Q, "HARDWARE_FIT_PATH", path)
    return path


def test_the_hardware_level_is_the_fit_and_an_explicit_setting_wins(fake_fit):
    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings({"fidelity": "hardware"}), "pac")
    assert setup.model.theta_dict()["m_L"] == 0.3
    assert setup.model.theta_dict()["bc2"] == pytest.approx(0.6701 * 1.5)
    assert setup.sensor.velocity == "difference" and setup.sensor.cutoff_hz == 30.0
    assert setup.sensor.counts_per_rev == 4096 and setup.limits is not None  # on top of the limits level
    assert setup.effectiveness.conversion.scale.tolist() == [1.1, 0.9]
    mine = sc.build(sc.settings({"fidelity": "hardware", "m_L": 0.0, "velocity": "speed",
                                 "plant_error": {"m2": 0.1}}), "pac")
    assert mine.model.theta_dict()["m_L"] == 0.0 and mine.sensor.velocity == "speed"  # the user's
    assert mine.model.theta_dict()["bc2"] == pytest.approx(0.6701 * 1.5)  # the fit's Coulomb scale stays
    assert mine.model.theta_dict()["m2"] == pytest.approx(0.4591 * 1.1)  # beside the user's own error


def test_the_hardware_level_without_its_fit_is_refused_naming_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(Q, "HARDWARE_FIT_PATH", tmp_path / "missing.json")
    sc = get_scenario("qarm-deficiency60")
    with pytest.raises(ParameterError, match="fit-ch5 --install"):
        sc.build(sc.settings({"fidelity": "hardware"}), "pac")
    assert main(["run", "qarm-deficiency60", "--set", "fidelity=hardware", "--set", "t_final=0.2"]) == 2
    assert "fidelity" in capsys.readouterr().err


@pytest.mark.slow
def test_a_short_fit_runs_end_to_end_and_its_report_section(tmp_path, monkeypatch):
    """Two generations of 10 candidates on 1 s runs: the search, the held-out case, the ablation and the
    claims table (the numbers mean nothing at 1 s)."""
    report = F.fit_hardware(tmp_path / "fit", popsize=2, generations=1, workers=1, t_final=1.0, seed=3)
    assert set(report["best"]) == {p.name for p in F.PARAMETERS}
    for p in F.PARAMETERS:
        assert p.low <= report["best"][p.name] <= p.high
    scores = report["scores"]
    assert set(scores) == {"fitted", "motor (before)", *(f"without {k}" for k in F.OFF)}
    assert report["search"]["evaluations"] == 20 and len(report["search"]["history"]) == 2
    assert scores["fitted"]["fit_cases"] <= min(h["best"] for h in report["search"]["history"]) + 1e-12
    assert json.loads((tmp_path / "fit" / "fit.json").read_text())["held_out"] == "deficiency40"
    again = F.fit_hardware(tmp_path / "fit", popsize=2, generations=1, workers=1, t_final=1.0, seed=3)
    assert again["best"] == report["best"]  # the same search, its sweeps reused
    monkeypatch.setattr(Q, "HARDWARE_FIT_PATH", tmp_path / "fit" / "fit.json")
    outcomes = F.run_hardware_cases(tmp_path / "camp", True, {"t_final": 1.0})
    md = F.hardware_markdown(report, outcomes)
    assert "## Simulation against the hardware" in md and "(held out of the fit: predicted)" in md
    assert "Which conclusions of chapter 5 survive" in md and md.count("### Table 5.") == 5


def test_the_thesis_tables_show_the_claims_they_are_checked_against():
    verdicts = [F._claim(check, THESIS_TABLES) for _, check in F.CLAIMS]
    assert verdicts == [True, True, True, True]
