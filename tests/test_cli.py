"""Command line: JSON contract, files, exit codes, error messages without tracebacks."""

import json
import subprocess
import sys

import pytest

from adaptarm.cli import main

SHORT = ["--set", "t_final=0.5"]


def run_cli(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_run_json_contract(capsys):
    code, out, _ = run_cli(capsys, "run", "thesis-ch4", "--controller", "bac", *SHORT, "--json")
    assert code == 0
    obj = json.loads(out)
    assert obj["scenario"] == "thesis-ch4" and obj["controller"] == "bac"
    assert obj["settings"]["t_final"] == 0.5 and obj["settings"]["kn"] == 0.5  # defaults included
    for key in ("ise", "ist", "rms_error_deg", "max_error_deg"):
        assert len(obj["metrics"][key]) == 2
    assert len(obj["final"]["delta_hat"]) == 2 and len(obj["final"]["phi_hat"]) == 5


def test_run_out_writes_trace_and_summary(capsys, tmp_path):
    code, out, _ = run_cli(capsys, "run", "thesis-ch4", "--controller", "pac", *SHORT, "--out", str(tmp_path), "--json")
    assert code == 0
    assert (tmp_path / "trace.parquet").stat().st_size > 0
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert len(saved.pop("trace_sha256")) == 64  # the trace's checksum, for a resumed study
    assert saved == json.loads(out)


def test_unknown_set_key_lists_valid_keys(capsys):
    code, out, err = run_cli(capsys, "run", "thesis-ch4", "--set", "gamma=3")
    assert code == 2 and out == ""
    assert "gamma" in err and "valid keys" in err and "gamma_delta" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("assignment", "name"),
    [("delta_min=-1.5", "delta_min"), ("delta_hat0=-0.9", "delta_hat0"), ("kn=-1", "kn"), ("t_final=-1", "t_final"),
     ("mode=hybrid", "mode"), ("q0=[1,2,3]", "q0"), ("kr=nan", "kr")],
)
def test_bad_values_exit_2_and_name_the_parameter(capsys, assignment, name):
    code, _, err = run_cli(capsys, "run", "thesis-ch4", "--controller", "bac", "--set", assignment)
    assert code == 2
    assert name in err and "Traceback" not in err


def test_bad_controller_and_scenario(capsys):
    assert run_cli(capsys, "run", "thesis-ch4", "--controller", "lqr")[0] == 2
    code, _, err = run_cli(capsys, "run", "no-such-scenario")
    assert code == 2 and "thesis-ch4" in err


def test_diverged_run_exits_3(capsys):
    code, out, err = run_cli(capsys, "run", "thesis-ch4", "--set", "state_bound=0.6", "--set", "t_final=5", "--json")
    assert code == 3
    assert json.loads(out)["diverged"] is True and "diverged at t" in err


def test_verify_json(capsys):
    code, out, _ = run_cli(capsys, "verify", "thesis-ch4", "--controller", "pac", "--horizon", "0.5", "--set", "rho=2.5", "--json")
    obj = json.loads(out)
    assert code == 0 and obj["passed"] is True
    names = {c["name"] for c in obj["checks"]}
    assert {"skew_symmetry", "regressor_identity", "projection_property", "lyapunov_identity_pac", "lyapunov_proof_pac",
            "gain_condition", "effectiveness_within_proof_bounds", "update_paths", "bounding_function_3_29",
            "lyapunov_decrease_3_44"} <= names
    assert all(set(c) >= {"name", "passed", "value", "tolerance"} for c in obj["checks"])


def test_argparse_usage_error_exits_2_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "adaptarm", "run"], capture_output=True, text=True)
    assert proc.returncode == 2 and "usage" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "adaptarm", "run", "thesis-ch4", "--set", "x=1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_reproduce_writes_both_chapters(tmp_path, capsys):
    code = main(["reproduce", "--out", str(tmp_path), "--skip-sensitivity", "--set", "t_final=0.5"])
    assert code == 0
    report = (tmp_path / "report.md").read_text()
    assert "Table 4.1 beside the thesis" in report and "Table 5.5: 80 % deficiency" in report
    assert (tmp_path / "report.html").read_text().startswith("<!DOCTYPE html>")
    assert len(list((tmp_path / "ch4" / "figures").glob("*.png"))) == 9
    assert len(list((tmp_path / "ch5" / "figures").glob("*.png"))) == 15
    assert main(["reproduce", "--out", str(tmp_path), "--set", "colour=red"]) == 2


def test_json_output_is_strict_json(capsys):
    import json

    from adaptarm._io import dumps_strict

    assert dumps_strict({"a": float("nan"), "b": [1.0, float("inf")], "c": (2.0,)}) == '{"a": null, "b": [1.0, null], "c": [2.0]}'

    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    assert main(["run", "thesis-ch4", "--controller", "pd", "--set", "t_final=0.05", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert summary["bound_enforcements"] == [0, 0]


@pytest.mark.parametrize(("setting", "named"), [
    ("t_final=1e9", "t_final"), ("rate_hz=1e9", "rate_hz"), ("t_final=0.0001", "t_final"),
    ("substeps=100000", "substeps"),
])
def test_simulation_limits_are_clean_errors_naming_the_setting(capsys, setting, named):
    assert main(["run", "thesis-ch4", "--set", setting]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {named}:") and "Traceback" not in err and "ValidationError" not in err


def test_an_unwritable_out_fails_before_the_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["run", "thesis-ch4", "--out", str(blocker / "sub"), "--set", "t_final=0.01"]) == 2
    assert "--out: cannot write" in capsys.readouterr().err


def test_the_run_table_keeps_its_units(capsys):
    code, out, _ = run_cli(capsys, "run", "thesis-ch4", "--set", "t_final=0.5")
    assert code == 0
    for unit in ("integral e^2 [rad^2 s]", "integral tau^2 [N^2 m^2 s]", "RMS error [deg]", "max error [deg]"):
        assert unit in out


def _cells(text):
    """The words of a printed table: what is between its borders and spaces."""
    import re

    return set(re.split(r"[\s│┃|]+", text))


@pytest.mark.parametrize("columns", ["80", "40", "24"])
def test_a_seven_joint_run_table_keeps_every_number_whole_at_any_width(capsys, monkeypatch, columns):
    """Piped or CI output (no terminal: COLUMNS, else 80): every number of the --json output is in the
    table whole, as the table prints it (.4g); the table splits into parts, or below about 30 columns
    into one line per cell, instead of cutting its cells."""
    monkeypatch.setenv("COLUMNS", columns)
    argv = ["run", "arm7", "--set", "t_final=0.5"]
    code, text, _ = run_cli(capsys, *argv)
    assert code == 0 and "…" not in text
    code, out, _ = run_cli(capsys, *argv, "--json")
    summary = json.loads(out)
    m = summary["metrics"]
    numbers = [*m["ise"], *m["ist"], *m["rms_error_deg"], *m["max_error_deg"], *summary["final"]["delta_hat"],
               *summary["bound_enforcements"]]
    assert len(numbers) == 6 * 7
    cells = _cells(text)
    missing = [f"{v:.4g}" for v in numbers if f"{v:.4g}" not in cells]
    assert not missing, missing
    if columns == "80":
        assert "(part 1 of 2)" in text and max(len(line) for line in text.splitlines()) <= 80


def test_the_validate_and_verify_tables_keep_every_number_whole_at_80_columns(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["run", "arm7", "--set", "t_final=0.5", "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    code, text, _ = run_cli(capsys, "validate", str(tmp_path / "run"), "--out", str(tmp_path / "v"))
    assert code == 0 and "…" not in text
    metrics = json.loads((tmp_path / "v" / "validate.json").read_text())["metrics"]  # what --json prints
    numbers = [v for row in metrics for k, v in row.items() if k != "run"]
    assert len(numbers) == 3 * (2 * 7 + 2)
    cells = _cells(text)
    assert not [f"{v:.4g}" for v in numbers if f"{v:.4g}" not in cells]
    code, text, _ = run_cli(capsys, "verify", "thesis-ch4", "--horizon", "1")
    _, out, _ = run_cli(capsys, "verify", "thesis-ch4", "--horizon", "1", "--json")
    cells = _cells(text)
    for check in json.loads(out)["checks"]:
        assert {check["name"], f"{check['value']:.3g}", f"{check['tolerance']:.3g}"} <= cells, check["name"]


def test_an_error_message_is_one_line_whatever_the_width():
    """Piped stderr (no terminal, COLUMNS=40): the error is printed as one line, never folded at the width,
    so that a path, a key or a number in it can be copied from a log whole."""
    import os

    env = dict(os.environ, COLUMNS="40")
    done = subprocess.run([sys.executable, "-m", "adaptarm", "run", "thesis-ch4", "--set", "no_such_setting_with_a_long_name=1"],
                          capture_output=True, text=True, env=env, check=False)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: no_such_setting_with_a_long_name: unknown setting"), lines
    assert len(lines[0]) > 200 and "valid keys: " in lines[0] and "t_final" in lines[0]
