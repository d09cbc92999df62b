"""The thesis's controllers on the URDF arms: ``adaptarm run``, a per-joint step fault, a sweep, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.scenarios import get_scenario

pytest.importorskip("pinocchio")


def _run_json(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(("controller", "engine", "t_final"), [("sac", "python", 0.2), ("bac", "python", 0.2),
                                                           ("pac", "auto", 1.0)])
def test_the_three_controllers_run_on_the_three_joint_arm(capsys, controller, engine, t_final):
    # SAC and BAC on the Python engine, briefly: each compiled law is another 30 s of compilation on a
    # fresh machine, and the compiled loop is the same source (engines agree: next tests)
    code, out, err = _run_json(capsys, "run", "planar3", "--controller", controller, "--set", f"t_final={t_final}",
                               "--set", f"engine={engine}", "--json")
    assert code == 0, err
    summary = json.loads(out)
    # SAC does not compensate the 60 % deficiency (as in the thesis); BAC and PAC estimate it
    bound = 60.0 if controller == "sac" else 5.0
    assert len(summary["metrics"]["ise"]) == 3 and max(summary["metrics"]["max_error_deg"]) < bound
    if engine == "auto":
        assert summary["engine"] == "compiled" or pytest.importorskip("numba") is None


def test_a_step_fault_on_one_joint_of_the_seven_joint_arm_is_tracked(capsys):
    # the estimate starts at the deficiency before the fault: only the faulty joint's should move
    before, after = [-0.5] * 7, [-0.5] * 7
    after[0] = -0.85
    code, out, err = _run_json(capsys, "run", "arm7", "--controller", "pac", "--set", "t_final=1.5", "--set",
                               f"delta={json.dumps(before)}", "--set", f"delta_after={json.dumps(after)}", "--set",
                               "t_fault=0.2", "--set", "gamma_delta=40", "--set", "delta_hat0=-0.5", "--json")
    assert code == 0, err
    final = json.loads(out)["final"]["delta_hat"]
    assert final[0] < -0.6 and all(abs(d + 0.5) < 0.1 for d in final[1:])  # only joint 1's estimate moved


def test_engines_agree_on_the_three_joint_arm():
    pytest.importorskip("numba")
    scenario = get_scenario("planar3")
    compiled = scenario.run(scenario.settings({"t_final": 0.05, "engine": "compiled"}), "pac")
    python = scenario.run(scenario.settings({"t_final": 0.05, "engine": "python"}), "pac")
    np.testing.assert_allclose(python.q, compiled.q, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(python.delta_hat, compiled.delta_hat, rtol=1e-10, atol=1e-13)


def test_a_per_joint_deficiency_sweep_on_the_three_joint_arm(tmp_path):
    from adaptarm.sweeps import load_runs, parse_spec, run_sweep

    spec = parse_spec({"scenario": "planar3", "controllers": ["pac"], "settings": {"t_final": 0.5},
                       "grid": [{"key": "delta[0]", "values": [-0.8, -0.3]}, {"key": "delta[2]", "values": [-0.5]}]})
    run_sweep(spec, tmp_path, workers=1)
    runs = load_runs(tmp_path)
    assert runs["delta[0]"].tolist() == [-0.8, -0.3] and (runs["error"] == "").all() and not runs["diverged"].any()


@pytest.mark.parametrize(("setting", "named"), [
    ("amplitude=[0.1,0.2]", "amplitude"), ("kr=[1,2]", "kr"), ("plant_error={\"link9.m\":0.1}", "plant_error"),
    ("gamma_phi=[1,2,3]", "gamma_phi"), ("q0=[0,0,0,0]", "q0"),
])
def test_bad_settings_on_a_urdf_arm_exit_2_naming_them(capsys, setting, named):
    code, _, err = _run_json(capsys, "run", "planar3", "--set", setting)
    assert code == 2 and err.startswith(f"error: {named}") and "Traceback" not in err


def test_any_urdf_file_is_a_scenario_in_run_and_in_a_sweep_spec(tmp_path, capsys, monkeypatch):
    """``urdf:PATH`` runs the study on a file's arm; in a sweep specification a relative path is
    taken from the specification's folder; a missing file or no path exits 2 naming the scenario."""
    import shutil
    from pathlib import Path

    from adaptarm.models.urdf import shipped_urdf
    from adaptarm.sweeps import load_runs, load_spec, run_sweep

    shutil.copy(shipped_urdf("planar3"), tmp_path / "my_arm.urdf")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "urdf:my_arm.urdf", "--controller", "bac", "--set", "t_final=0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["metrics"]["rms_error_deg"]) == 3
    edited = (tmp_path / "my_arm.urdf").read_text().replace('<mass value="1.5"/>', '<mass value="2.5"/>')
    (tmp_path / "my_arm.urdf").write_text(edited + "\n")  # an edited file is read again
    assert get_scenario("urdf:my_arm.urdf").model.parameter_dict()["link1.m"] == 2.5
    empty = '<robot name="e"><link name="base"/></robot>'
    (tmp_path / "empty.urdf").write_text(empty)
    assert main(["run", "urdf:empty.urdf"]) == 2 and "no movable joint" in capsys.readouterr().err
    for bad in ("urdf:", "urdf:nowhere.urdf"):
        assert main(["run", bad]) == 2 and "error: scenario: " in capsys.readouterr().err
    example = Path(__file__).resolve().parents[1] / "examples" / "urdf-deficiency.toml"
    spec = load_spec(example)
    assert spec.scenario == f"urdf:{shipped_urdf('planar3').resolve()}"
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "s.toml").write_text(
        'scenario = "urdf:../my_arm.urdf"\ncontrollers = ["pac"]\n[settings]\nt_final = 0.3\n'
        '[[grid]]\nkey = "delta[1]"\nvalues = [-0.7, -0.2]\n')
    small = load_spec(tmp_path / "specs" / "s.toml")
    run_sweep(small, tmp_path / "out", workers=1)
    runs = load_runs(tmp_path / "out")
    assert runs["delta[1]"].tolist() == [-0.7, -0.2] and (runs["error"] == "").all()


@pytest.mark.slow
def test_verify_passes_on_the_seven_joint_arm_with_its_gains(capsys):
    """The issue's bar: every check of ``adaptarm verify arm7`` passes with the scenario's gains,
    the proof's premise (3.29) and PAC's projection inequality (3.47) included (about 90 s)."""
    code, out, err = _run_json(capsys, "verify", "arm7", "--controller", "pac", "--json")
    checks = json.loads(out)
    checks = checks["checks"] if isinstance(checks, dict) else checks
    failed = {c["name"]: c["detail"] for c in checks if not c["passed"]}
    assert code == 0 and not failed, failed
    by_name = {c["name"]: c for c in checks}
    assert by_name["bounding_function_3_29"]["value"] < 1.0
    assert "vacuous" not in by_name["lyapunov_proof_pac"]["detail"]
