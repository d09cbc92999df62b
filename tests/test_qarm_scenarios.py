"""QArm scenarios, fidelity layers, compiled engine agreement on the QArm, campaign command line."""

import json

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import CASES, SCENARIOS, get_scenario
from adaptarm.simulation import simulate
from adaptarm.simulation.plant import JointLimits
from adaptarm.verification.checks import ideal_plant, lyapunov_checks


def test_every_case_is_registered():
    assert {f"qarm-{c}" for c in CASES} <= set(SCENARIOS)
    s = get_scenario("qarm-overdrive40").settings()
    assert (s.delta, s.delta_min, s.delta_max, s.delta_hat0, s.gamma_delta) == (0.4, 0.2, 0.6, 0.5, 5.0)
    s = get_scenario("qarm-deficiency20").settings()
    assert (s.delta, s.delta_max, s.gamma_phi_for("bac"), s.gamma_phi_for("pac")) == (-0.2, -0.1, 3.0, 1.0)


@pytest.mark.parametrize(("overrides", "name"), [
    ({"fidelity": "perfect"}, "fidelity"), ({"delta_min": -1.2}, "delta_min"), ({"delta_hat0": 0.0}, "delta_hat0"),
    ({"case": "x"}, "case"), ({"pwm_limit": 2.0}, "pwm_limit"), ({"regressor": "typed"}, "regressor"),
])
def test_bad_qarm_settings(overrides, name):
    sc = get_scenario("qarm-deficiency60")
    with pytest.raises(ParameterError, match=name):
        sc.build(sc.settings(overrides), "bac")


def test_unknown_case():
    with pytest.raises(ParameterError, match="deficiency60"):
        get_scenario("qarm-deficiency50")


@pytest.mark.parametrize(("fidelity", "regressor", "extra"), [
    *[(f, r, {}) for f in ("motor", "sensing", "limits") for r in ("derived", "as_printed")],
    ("ideal", "derived", {}), ("friction", "derived", {}), ("sensing", "derived", {"velocity": "difference"}),
])
def test_compiled_engine_agrees_on_the_qarm_chain(fidelity, regressor, extra):
    sc = get_scenario("qarm-deficiency40")
    # the bare rigid body is unstable at 500 Hz with these gains (README): it runs at 5 kHz here
    motion = {"rate_hz": 5000.0} if fidelity in ("ideal", "friction") else {"amplitude_deg": [30.0, 60.0]}
    runs = [sc.run(sc.settings({"fidelity": fidelity, "t_final": 1.5, "engine": e, "regressor": regressor,
                                **motion, **extra}), "pac") for e in ("python", "compiled")]
    py, nb = runs
    assert nb.meta["engine"] == "compiled"
    if fidelity in ("ideal", "friction", "motor"):  # same arithmetic, different order: round-off
        np.testing.assert_allclose(nb.q, py.q, atol=1e-9)
        np.testing.assert_allclose(nb.tau, py.tau, rtol=1e-7, atol=1e-7)
    else:  # encoder quantisation: a round-off at a count boundary flips one count (1.5e-3 rad) once
        np.testing.assert_allclose(nb.q, py.q, atol=1e-4)
    for stage in ("saturation", "rate_limit", "joint_limit"):
        assert nb.stage_fraction(stage) == pytest.approx(py.stage_fraction(stage), abs=2e-3)
    if fidelity != "ideal" and fidelity != "friction":
        assert max(py.stage_fraction("saturation") + py.stage_fraction("rate_limit")) > 0  # the chain acted


@pytest.mark.parametrize(("scenario", "controller"), [
    *[("thesis-ch4", c) for c in ("sac", "bac", "pac", "pd")], *[("qarm-deficiency60", c) for c in ("sac", "bac", "pd")],
])
def test_engines_agree_on_every_built_in_scenario_and_controller(scenario, controller):
    pytest.importorskip("numba")
    sc = get_scenario(scenario)
    py, nb = (sc.run(sc.settings({"t_final": 1.0, "engine": e}), controller) for e in ("python", "compiled"))
    assert nb.meta["engine"] == "compiled" and py.meta["engine"] == "python"
    for name in ("q", "dq", "tau", "tau_applied", "phi_hat", "delta_hat"):
        np.testing.assert_allclose(getattr(nb, name), getattr(py, name), rtol=1e-9, atol=1e-9, err_msg=name)
    for name, values in py.stage_outputs.items():
        np.testing.assert_allclose(nb.stage_outputs[name], values, rtol=1e-9, atol=1e-12, err_msg=name)


def test_joint_limits_are_reported():
    sc = get_scenario("qarm-deficiency20")
    setup = sc.build(sc.settings({"fidelity": "motor", "t_final": 3.0, "amplitude_deg": [10.0, 40.0]}), "pac")
    tight = JointLimits(np.radians([-85.0, -5.0]), np.radians([85.0, 5.0]))
    res = simulate(setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0,
                   setup.options, sensor=setup.sensor, limits=tight)
    assert res.stage_fraction("joint_limit")[1] > 0.1
    assert np.all(np.abs(res.q[:, 1]) <= np.radians(5.0) + 1e-12)
    assert res.summary()["hit_joint_limit"] is True


def test_lyapunov_identity_bac_on_the_two_joint_qarm_ideal_plant():
    sc = get_scenario("qarm-deficiency60")
    identity, proof, bounding, decrease = lyapunov_checks(ideal_plant(sc.build(sc.settings(), "bac")), horizon=2.0)
    assert identity.passed and identity.value < 1e-5, identity
    assert proof.passed and proof.value < 1e-5, proof
    # friction and rotor inertia are outside the thesis's regressor: X does not vanish with z, (3.29)
    # cannot hold and dV/dt goes positive, whatever rho
    assert not bounding.passed and "outside the controller's regressor" in bounding.detail
    assert not decrease.passed and "(3.29)" in decrease.detail


def test_ideal_plant_at_500_hz_diverges_and_says_so():
    # the thesis's gains on the bare rigid body (no rotor inertia, no back-EMF) are unstable at 500 Hz
    code = main(["run", "qarm-deficiency60", "--controller", "bac", "--set", "fidelity=ideal", "--set", "t_final=1"])
    assert code == 3


def test_campaign_json_contract(tmp_path, capsys):
    code = main(["campaign", "thesis-ch5", "--set", "t_final=0.5", "--skip-sensitivity", "--out", str(tmp_path), "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert code == 0 and obj["fidelity"] == "motor" and len(obj["cases"]) == 15
    first = obj["cases"][0]
    assert {"case", "controller", "metrics", "saturation_fraction"} <= set(first)
    assert len(first["metrics"]["ise"]) == 2 and len(first["saturation_fraction"]) == 2
    assert (tmp_path / "campaign-ch5.md").exists() and (tmp_path / "campaign-ch5.html").exists()
    assert len(list((tmp_path / "ch5" / "figures").glob("*.png"))) == 15
    # resume: a second call loads every run
    code = main(["campaign", "thesis-ch5", "--set", "t_final=0.5", "--skip-sensitivity", "--out", str(tmp_path), "--json"])
    again = json.loads(capsys.readouterr().out)["cases"]
    assert code == 0
    for a, b in zip(again, obj["cases"], strict=True):
        assert (a["case"], a["controller"]) == (b["case"], b["controller"])
        for key in ("ise", "ist", "max_error_deg"):
            np.testing.assert_allclose(a["metrics"][key], b["metrics"][key], rtol=1e-12)
        assert a["saturation_fraction"] == b["saturation_fraction"]


def test_campaign_bad_input(tmp_path, capsys):
    assert main(["campaign", "thesis-ch9", "--out", str(tmp_path)]) == 2
    assert main(["campaign", "thesis-ch5", "--fidelity", "best", "--out", str(tmp_path)]) == 2
    assert "fidelity" in capsys.readouterr().err
