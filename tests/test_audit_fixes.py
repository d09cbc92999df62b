"""Regression tests of the fixes the issue 20 audit asked for (the URDF continuous joint is in
``test_urdf.py``): the hardware fidelity's velocity filter, when the printed PAC's estimate leaves its
bounds, and the chapter 5 conclusions worded with their sensitivity to the fitted effects."""

from __future__ import annotations

import json
import pickle
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.cli import main
from adaptarm.errors import ParameterError, SimulationDiverged
from adaptarm.scenarios import get_scenario
from adaptarm.scenarios.base import DivergedAfterLeavingBounds
from adaptarm.scenarios.qarm_ch5 import HARDWARE_FIT_PATH, with_hardware_effects

REPO = Path(adaptarm.__file__).resolve().parents[2]
README = " ".join((REPO / "README.md").read_text().split())  # the text with its line breaks undone
QARM = get_scenario("qarm-deficiency60")
CH4 = get_scenario("thesis-ch4")
PRINTED_CONTINUOUS = {"mode": "continuous", "update_sign": "as_printed"}


# -- fidelity = hardware and velocity_cutoff_hz ---------------------------------------------------


def test_the_hardware_fidelity_takes_a_velocity_cutoff_and_uses_it():
    settings = QARM.settings({"fidelity": "hardware", "velocity_cutoff_hz": 20.0})  # refused before the fix
    merged = with_hardware_effects(settings)
    assert (merged.velocity, merged.velocity_cutoff_hz) == ("difference", 20.0)  # the user's cutoff, the fit's channel
    sensor = QARM.build(settings, "pac").sensor
    assert sensor is not None and sensor.describe()["cutoff_hz"] == 20.0 and sensor.describe()["velocity"] == "difference"
    fitted = QARM.build(QARM.settings({"fidelity": "hardware"}), "pac").sensor.describe()  # the fit's own cutoff
    assert fitted["cutoff_hz"] == pytest.approx(json.loads(HARDWARE_FIT_PATH.read_text())["settings"]["velocity_cutoff_hz"])


@pytest.mark.parametrize(("sets", "named", "says"), [
    ({"velocity": "speed", "velocity_cutoff_hz": 20.0}, "velocity_cutoff_hz", "needs velocity = difference"),
    ({"speed_unit_rpm": 0.229}, "speed_unit_rpm", "needs velocity = speed"),  # the fit differences the angle
])
def test_the_hardware_fidelity_still_refuses_an_option_of_the_other_channel(sets, named, says):
    with pytest.raises(ParameterError, match=says) as info:
        QARM.settings({"fidelity": "hardware", **sets})
    assert info.value.parameter == named


def test_the_command_line_takes_the_cutoff_under_the_hardware_fidelity(capsys):
    # the refusal came from the settings, parsed from --set as the run parses them (a 100 s QArm run is not needed)
    from adaptarm.scenarios import parse_assignments

    settings = QARM.settings(parse_assignments(["fidelity=hardware", "velocity_cutoff_hz=20"]))
    assert settings.velocity_cutoff_hz == 20.0
    assert main(["run", "qarm-deficiency60", "--controller", "pac", "--set", "fidelity=hardware", "--set",
                 "velocity_cutoff_hz=20", "--set", "velocity=speed"]) == 2
    assert "velocity_cutoff_hz" in capsys.readouterr().err


# -- when the printed PAC's estimate leaves its bounds ---------------------------------------------


def test_a_completed_run_says_when_its_estimate_left_its_bounds():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        printed = CH4.run(CH4.settings({**PRINTED_CONTINUOUS, "t_final": 0.05}), "pac").summary()
        proof = CH4.run(CH4.settings({"t_final": 0.5}), "pac").summary()
    # the printed law drives the estimate out of [-0.77, -0.5] within milliseconds, and through -1
    assert printed["estimate_left_bounds_at"] == pytest.approx([0.003, 0.003], abs=1e-12)
    assert printed["estimate_reached_minus_one_at"] == pytest.approx([0.004, 0.004], abs=1e-12)
    assert proof["estimate_left_bounds_at"] == [None, None] and proof["estimate_reached_minus_one_at"] == [None, None]
    assert "estimate_left_bounds_at" not in CH4.run(CH4.settings({"t_final": 0.5}), "pd").summary()  # no bounds


def test_a_diverged_run_says_when_its_estimate_left_its_bounds_long_before_the_guard_tripped(capsys):
    with pytest.raises(DivergedAfterLeavingBounds) as info:
        CH4.run(CH4.settings({**PRINTED_CONTINUOUS, "t_final": 3.0}), "pac")
    exc = info.value
    assert isinstance(exc, SimulationDiverged) and exc.time == pytest.approx(2.034, abs=0.01)  # the guard
    assert exc.left_bounds_at == pytest.approx([0.003, 0.003], abs=1e-12)  # 3 ms, not 2 s
    assert exc.reached_minus_one_at == pytest.approx([0.004, 0.004], abs=1e-12) and exc.resolution_s == pytest.approx(1e-3)
    assert "left its bounds at t = 0.003 s and reached -1 at t = 0.004 s" in str(exc)
    again = pickle.loads(pickle.dumps(exc))  # a process pool can carry it back
    assert str(again) == str(exc) and again.left_bounds_at == exc.left_bounds_at
    code = main(["run", "thesis-ch4", "--controller", "pac", "--set", "mode=continuous", "--set", "update_sign=as_printed",
                 "--set", "t_final=3"])
    err = " ".join(capsys.readouterr().err.split())
    assert code == 3 and "left its bounds at t = 0.003 s" in err and "Traceback" not in err


def test_the_readme_states_when_the_printed_pac_leaves_its_bounds():
    assert "it diverges at t = 2.0 s" not in README and "PAC diverges in continuous time (at t = 2.0 s" not in README
    assert "the estimate leaves its bounds at t = 3 ms and passes -1 at 4 ms" in README
    assert "divergence guard trips only at t = 2.03 s" in README


# -- the chapter 5 conclusions and their sensitivity ----------------------------------------------


def _tables(entries: list[float | None], cases: list[str], controllers: list[str]) -> dict[str, dict[str, list]]:
    return {case: {c: entries[(i * len(controllers) + k) * 4:(i * len(controllers) + k) * 4 + 4]
                   for k, c in enumerate(controllers)} for i, case in enumerate(cases)}


def _best_tracker(table: dict[str, dict[str, list]], case: str) -> str | None:
    sums = {c: (None if None in row[:2] else row[0] + row[1]) for c, row in table[case].items()}
    return None if None in sums.values() else min(sums, key=sums.get)  # type: ignore[arg-type]


def test_the_readmes_sensitivity_statement_is_what_the_fits_ablation_runs_show():
    fit = json.loads(HARDWARE_FIT_PATH.read_text())
    cases, controllers = fit["cases"], fit["controllers"]
    deficiency = [c for c in cases if c.startswith("deficiency")]
    tables = {name: _tables(entries, cases, controllers) for name, entries in fit["entries"].items()}
    best = {name: {case: _best_tracker(t, case) for case in deficiency} for name, t in tables.items()}
    assert set(best["fitted"].values()) == {"bac"}  # the fitted simulation: BAC, not PAC, tracks best
    gaps = [100 * (sum(tables["fitted"][c]["pac"][:2]) / sum(tables["fitted"][c]["bac"][:2]) - 1) for c in deficiency]
    assert round(min(gaps)) == 3 and round(max(gaps)) == 11  # "3 to 11 % above BAC's"
    assert [c for c in deficiency if best["without coulomb_scale"][c] == "pac"] == ["deficiency60", "deficiency80"]
    assert [c for c in deficiency if best["without cutoff_hz"][c] is None] == ["deficiency20"]  # BAC diverges there
    assert all(best["without cutoff_hz"][c] == "pac" for c in deficiency[1:])
    for name in ("without m_L", "without pwm_scale_shoulder", "without pwm_scale_elbow"):
        assert best[name] == best["fitted"], name
    assert set(best["motor (before)"].values()) == {"pac"}
    assert fit["scores"]["fitted"]["fit_cases"] == pytest.approx(0.97, abs=0.005)  # "a factor of 9 on average"
    for phrase in ("without the Coulomb scale PAC tracks best in 2 of the 4 deficiency cases (60 and 80 %)",
                   "without the velocity low-pass PAC is ahead of BAC in the 3 cases where BAC completes (BAC diverges "
                   "at 20 %)", "its summed error integral is 3 to 11 % above BAC's",
                   "cannot settle a 3-11 % gap"):
        assert phrase in README, phrase


def test_the_readme_words_the_conclusions_as_what_the_fitted_simulation_reproduces():
    assert not re.search(r"conclusions checked do not survive", README)
    assert "the fitted simulation reproduces two" in README and "does not reproduce two" in README


def test_a_sweep_records_the_divergence_without_a_second_run(tmp_path, monkeypatch):
    import adaptarm.scenarios.base as base
    from adaptarm.sweeps import load_runs, parse_spec, run_sweep

    def no_rerun(*args, **kwargs):
        raise AssertionError("a sweep row must not rerun a diverged run")

    monkeypatch.setattr(base, "_estimate_exits_before", no_rerun)
    spec = parse_spec({"scenario": "thesis-ch4", "controllers": ["pac"], "settings": {**PRINTED_CONTINUOUS, "t_final": 3.0},
                       "grid": [{"key": "kn", "values": [0.5]}]})
    run_sweep(spec, tmp_path / "s", workers=1)
    row = load_runs(tmp_path / "s").iloc[0]
    assert bool(row["diverged"]) and row["diverged_time"] == pytest.approx(2.034, abs=0.01)
    with pytest.raises(AssertionError, match="must not rerun"):  # the same run outside a sweep does
        CH4.run(CH4.settings({**PRINTED_CONTINUOUS, "t_final": 3.0}), "pac")


@pytest.mark.parametrize("engine, mode", [("python", "sampled"), ("compiled", "sampled"), ("python", "continuous")])
def test_bac_log_odds_are_a_coordinate_not_a_state_to_bound(engine, mode):
    """BAC's log-odds grow without limit as the estimate nears its bound (here within 1e-14 of it: |l| = 32
    and rising); the run's state bound (30) applies to what is physical, so the run completes with the
    estimate on its bound, while a physical state beyond the bound still stops it."""
    sc = get_scenario("thesis-ch4")
    near = [-0.77 + 1e-14 * 0.27] * 2
    settings = sc.settings({"t_final": 0.3, "state_bound": 30.0, "delta_hat0": near, "engine": engine, "mode": mode})
    res = sc.run(settings, "bac")
    assert np.abs(res.states["delta_log_odds"]).max() > 30.0
    np.testing.assert_allclose(res.delta_hat[-1], [-0.77, -0.77], rtol=0, atol=1e-9)
    # phi_hat0 holds 3.473: beyond a bound of 3 it is still a divergence, named
    tight = sc.settings({"t_final": 0.3, "state_bound": 3.0, "engine": engine, "mode": mode})
    with pytest.raises(SimulationDiverged, match="phi_hat"):
        sc.run(tight, "bac")
