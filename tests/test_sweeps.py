"""Sweeps: specification, expansion, resume, executors (process pool, Dask LocalCluster), replay, report."""

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.sweeps import (
    Expansion,
    load_runs,
    parse_spec,
    run_sweep,
    write_sweep_report,
)

BASE = {
    "scenario": "thesis-ch4", "controllers": ["sac", "pac"], "seed": 7, "chunk_size": 3,
    "settings": {"t_final": 1.0, "delta_min": -0.95, "delta_max": 0.6},
    "grid": [{"key": "delta[0]", "linspace": [-0.9, 0.3, 3]}, {"key": "delta[1]", "values": [-0.5, 0.0]}],
}
RANDOM = {**BASE, "grid": [{"key": "delta[0]", "values": [-0.8, -0.2]}], "draws": 3,
          "random": [{"key": "kn", "dist": "loguniform", "low": 0.4, "high": 2.0}],
          "model_error": {"relative": 0.1}}


def table(folder):
    return load_runs(folder).drop(columns=["wall_time_s"])


def test_expansion_order_values_and_seeds_do_not_depend_on_the_split():
    exp = Expansion(parse_spec(RANDOM))
    assert exp.n_runs == 2 * 3 * 2
    runs = [exp.run(i) for i in range(exp.n_runs)]
    assert [r.controller for r in runs[:4]] == ["sac", "pac", "sac", "pac"]
    assert runs[0].varied == runs[1].varied  # the controllers of one point and draw see the same draws
    assert runs[0].varied["kn"] != runs[2].varied["kn"]  # another draw
    assert runs[0].overrides["delta"] == [-0.8, -0.75] and runs[6].overrides["delta"] == [-0.2, -0.75]
    assert 0.4 <= min(r.varied["kn"] for r in runs) and max(r.varied["kn"] for r in runs) <= 2.0
    errors = [v for r in runs for k, v in r.varied.items() if k.startswith("plant_error.")]
    assert len(errors) == 12 * 5 and max(abs(e) for e in errors) <= 0.1
    again = Expansion(parse_spec({**RANDOM, "chunk_size": 5}))
    assert [again.run(i).varied for i in range(exp.n_runs)] == [r.varied for r in runs]


def test_sweep_table_is_complete_and_rows_replay_exactly(tmp_path, capsys):
    pytest.importorskip("numba")
    _, stats = run_sweep(parse_spec(RANDOM), tmp_path / "s", workers=1)
    df = load_runs(tmp_path / "s")
    assert stats["computed"] == len(df) == 12 and list(df["run"]) == list(range(12))
    assert not df["diverged"].any() and (df["engine"] == "compiled").all()
    assert df["plant_error.p1"].nunique() == 6  # one draw per point and draw, shared by the controllers
    for i in (0, 7):
        argv = shlex.split(df["command"][i])[1:] + ["--json"]
        assert main(argv) == 0
        replay = json.loads(capsys.readouterr().out)
        assert replay["metrics"]["ise"] == [df[f"ise{j}"][i] for j in (1, 2)]  # bit for bit
        assert replay["metrics"]["max_error_deg"] == [df[f"max_error_deg{j}"][i] for j in (1, 2)]


def test_a_killed_sweep_resumes_without_recomputing_and_equals_an_uninterrupted_one(tmp_path):
    pytest.importorskip("numba")
    spec = {**BASE, "chunk_size": 1, "settings": {**BASE["settings"], "t_final": 3.0}}
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(_toml(spec))
    whole = tmp_path / "whole"
    run_sweep(parse_spec(spec), whole, workers=1)
    part = tmp_path / "part"
    proc = subprocess.Popen([sys.executable, "-m", "adaptarm", "sweep", str(spec_file), "--out", str(part),
                             "--workers", "1", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((part / "chunks").glob("chunk-*.parquet"))) < 3:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list((part / "chunks").glob("chunk-*.parquet")))
    assert 3 <= done < 12 and not (part / "runs.parquet").exists()
    (part / "chunks" / "chunk-000001.parquet").write_bytes(b"garbage")  # a damaged chunk is recomputed too
    _, stats = run_sweep(parse_spec(spec), part, workers=1)
    assert stats["computed"] == 12 - done + 1
    pd.testing.assert_frame_equal(table(part), table(whole))


def test_process_pool_and_dask_local_cluster_give_the_same_table(tmp_path):
    pytest.importorskip("numba")
    pytest.importorskip("distributed")
    spec = parse_spec(BASE)
    run_sweep(spec, tmp_path / "inline", workers=1)
    _, pool = run_sweep(spec, tmp_path / "pool", workers=2)
    _, dask = run_sweep(spec, tmp_path / "dask", workers=2, dask="local")
    assert pool["executor"] == "processes" and dask["executor"] == "dask local"
    for other in ("pool", "dask"):
        pd.testing.assert_frame_equal(table(tmp_path / other), table(tmp_path / "inline"))


def test_a_different_spec_in_a_used_folder_is_refused(tmp_path):
    pytest.importorskip("numba")
    run_sweep(parse_spec({**BASE, "controllers": ["pac"], "grid": BASE["grid"][:1]}), tmp_path, workers=1)
    with pytest.raises(ParameterError, match="--out: .*another sweep"):
        run_sweep(parse_spec({**BASE, "controllers": ["sac"], "grid": BASE["grid"][:1]}), tmp_path, workers=1)


def test_report_maps_distributions_divergence_and_worst_runs(tmp_path):
    pytest.importorskip("numba")
    spec = {**BASE, "requirement": {"max_error_deg": 30.0},
            "grid": [{"key": "delta[0]", "values": [-0.9, 0.0]}, {"key": "kr[0]", "values": [0.55, 4000.0]}],
            "settings": {**BASE["settings"], "rate_hz": 100.0, "state_bound": 100.0}}
    run_sweep(parse_spec(spec), tmp_path, workers=1)
    df = load_runs(tmp_path)
    assert df["diverged"].any() and not df["diverged"].all()  # the huge gain at 100 Hz diverges
    assert (df.loc[df["diverged"], "diverged_signal"] != "").all()
    md = write_sweep_report(tmp_path).read_text()
    for part in ("## Per controller", "## Map of `ise`", "## Divergence", "worst runs", "adaptarm run thesis-ch4",
                 "meets requirement %"):
        assert part in md
    assert (tmp_path / "fig" / "map.png").stat().st_size > 1000 and (tmp_path / "report.html").exists()


BAD_SPECS = [
    ({"scenario": "thesis-ch9"}, "scenario"),
    ({"grid": [{"key": "deltaa", "values": [0.1]}]}, "grid[0].key"),
    ({"grid": [{"key": "delta[0]", "values": []}]}, "grid[0]"),
    ({"grid": [{"key": "delta[0]", "linspace": [0, 1, -2]}]}, "grid[0]"),
    ({"grid": [{"key": "delta[5]", "values": [0.1]}]}, "delta[5]"),
    ({"random": [{"key": "kn", "dist": "uniform", "low": 2.0, "high": 1.0}]}, "random[0]"),
    ({"random": [{"key": "kn", "dist": "loguniform", "low": 0.0, "high": 1.0}]}, "random[0]"),
    ({"draws": -1}, "draws"),
    ({"controllers": []}, "controllers"),
    ({"controllers": ["lqr"]}, "controllers"),
    ({"colour": "red"}, "colour"),
    ({"settings": {"t_finall": 1.0}}, "t_finall"),
    ({"grid": [{"key": "kr", "values": [0.1, -1.0]}]}, "kr"),
    ({"model_error": {"relative": 0.1, "parameters": ["g"]}}, "model_error.parameters"),
    ({"model_error": {"relative": 0.1, "parameters": []}}, "model_error.parameters"),
    ({"model_error": {"relative": 0.1}, "settings": {**BASE["settings"], "plant_error": {"p1": 0.1}}},
     "settings.plant_error"),
    ({"grid": [{"key": "mode[0]", "values": [0.1]}]}, "mode[0]"),
    ({"settings": {**BASE["settings"], "delta": [0.1, 0.2, 0.3]}, "grid": [{"key": "delta[0]", "values": [0.1]}]},
     "delta: expected one number or 2"),
    ({"grid": [{"key": "delta[0]", "values": ["abc"]}]}, "delta[0]"),
    ({"grid": [{"key": "delta[0]", "values": [True]}]}, "delta[0]"),
    ({"grid": [{"key": "delta_after[0]", "values": [0.1]}]}, "no per-joint default"),
    ({"grid": [{"key": "delta[0]", "linspace": [0.1, 1.0, 2_000_000_000]}]}, "grid[0]"),
    ({"grid": [{"key": "delta[00]", "values": [0.1]}]}, "grid[0].key"),
    ({"settings": {**BASE["settings"], "kn": 1.0}, "grid": [{"key": "kn", "values": [0.5]}]}, "also set in [settings]"),
    ({"metric": "isee"}, "metric: unknown metric"),
    ({"requirement": {"foo": 1.0}}, "requirement.foo"),
    ({"draws": 3}, "SPEC: draws > 1 needs a [[random]]"),
    ({"controllers": ["pac", "pac"]}, "listed twice"),
    ({"points": [{"kn": 0.5}, {"rho": 1.0}]}, "points[1] sets"),
    ({"points": [{"knn": 0.5}]}, "points.knn"),
    ({"points": [{"t_final": 0.5}]}, "points.t_final"),
    ({"points": [{"kn": -0.5}]}, "kn"),
    ({"points": [{}]}, "points[0] is empty"),
]


@pytest.mark.parametrize(("change", "named"), BAD_SPECS)
def test_bad_specs_exit_2_naming_the_key(tmp_path, capsys, change, named):
    spec_file = tmp_path / "bad.toml"
    spec_file.write_text(_toml({**BASE, **change}))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err
    assert not (tmp_path / "o" / "runs.parquet").exists()


def test_points_change_settings_together_and_multiply_the_grids():
    spec = parse_spec({**BASE, "points": [{"kn": 0.5, "rho": 0.2}, {"kn": 2.0, "rho": 0.0}]})
    exp = Expansion(spec)
    assert exp.n_runs == 2 * 6 * 2 and exp.varied_columns() == ["delta[0]", "delta[1]", "kn", "rho"]
    runs = [exp.run(i) for i in range(exp.n_runs)]
    first, last = runs[0], runs[-1]
    assert (first.overrides["kn"], first.overrides["rho"]) == (0.5, 0.2)  # points outer
    assert (last.overrides["kn"], last.overrides["rho"]) == (2.0, 0.0)
    assert [r.varied["delta[0]"] for r in runs[:12:2]] == [r.varied["delta[0]"] for r in runs[12::2]]  # grids inner


def test_shipped_examples_are_valid(tmp_path):
    import tomllib

    from adaptarm.hardware import build_setup, load_config, preflight
    from adaptarm.sweeps import load_spec

    paths = sorted(Path(__file__).parents[1].glob("examples/*.toml"))
    kinds = set()
    for path in paths:
        data = tomllib.loads(path.read_text())
        if "controllers" in data:  # a sweep specification
            exp = Expansion(load_spec(path))
            exp.check_all()
            assert exp.n_runs >= 100, path
            kinds.add("sweep")
        elif "columns" in data:  # a column map of an imported log
            import scipy.io

            from adaptarm.logs import import_log

            t = np.arange(0.0, 1.0, 0.002)
            values = np.column_stack([np.sin(t), np.cos(t), t, -t, 0 * t, 0 * t])
            mat = tmp_path / "lab.mat"
            scipy.io.savemat(mat, {"logsout": {"time": t[:, None], "signals": {"values": values}}})
            log = import_log(mat, path)
            np.testing.assert_allclose(log.q[:, 0], np.radians(np.sin(t)))
            kinds.add("import")
        else:  # a hardware configuration
            cfg = load_config(path)
            assert preflight(cfg, build_setup(cfg)), path
            kinds.add("hardware")
    assert kinds == {"sweep", "hardware", "import"} and len(paths) >= 5


def _value(v):
    """A TOML value (inline tables for dicts; JSON strings, numbers, booleans and arrays are TOML)."""
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return json.dumps(v)


def _toml(data):
    return "".join(f"{json.dumps(k)} = {_value(v)}\n" for k, v in data.items())


def test_requirement_holds_on_every_joint_and_excludes_diverged_runs():
    from adaptarm.sweeps.report import meets, metric_column

    df = pd.DataFrame({"diverged": [False, False, True, False], "error": ["", "", "", "bad"],
                       "rms_error_deg1": [1.0, 3.0, 0.1, 0.1], "rms_error_deg2": [2.5, 1.0, 0.1, 0.1],
                       "ise1": [0.1, 0.2, float("nan"), 0.0], "ise2": [0.3, 0.4, float("nan"), 0.0]})
    assert meets(df, {"rms_error_deg": 2.5}).tolist() == [True, False, False, False]
    assert metric_column(df, "ise").round(12).tolist()[:2] == [0.4, 0.6]
    assert np.isnan(metric_column(df, "ise")[2])
    with pytest.raises(ParameterError, match="--require: unknown metric 'isee'"):
        meets(df, {"isee": 1.0})


def test_a_step_fault_of_fixed_time_and_varied_size_runs(tmp_path):
    pytest.importorskip("numba")
    spec = {**BASE, "controllers": ["pac"], "settings": {**BASE["settings"], "delta": 0.0, "t_fault": 0.5},
            "grid": [{"key": "delta_after", "values": [-0.6, -0.3]}]}
    run_sweep(parse_spec(spec), tmp_path, workers=1)
    df = load_runs(tmp_path)
    assert df["delta_after"].tolist() == [-0.6, -0.3] and (df["error"] == "").all() and not df["diverged"].any()
    assert df["delta_hat_final1"][0] < df["delta_hat_final1"][1]  # each run saw its own fault


def test_chunks_of_another_spec_are_never_reused(tmp_path):
    pytest.importorskip("numba")
    one = {**BASE, "controllers": ["pac"], "grid": BASE["grid"][:1]}
    other = {**one, "settings": {**BASE["settings"], "kn": 0.7}}
    run_sweep(parse_spec(one), tmp_path / "s", workers=1)
    (tmp_path / "s" / "sweep.json").unlink()  # the folder no longer says which sweep it holds
    _, stats = run_sweep(parse_spec(other), tmp_path / "s", workers=1)
    assert stats["computed"] == stats["runs"]  # every chunk recomputed
    run_sweep(parse_spec(other), tmp_path / "fresh", workers=1)
    pd.testing.assert_frame_equal(table(tmp_path / "s"), table(tmp_path / "fresh"))
    (tmp_path / "s" / "sweep.json").write_text("{broken")
    with pytest.raises(ParameterError, match="damaged"):
        run_sweep(parse_spec(other), tmp_path / "s", workers=1)


def test_report_on_a_string_grid_and_a_random_dimension_and_bracketed_messages(tmp_path, capsys):
    pytest.importorskip("numba")
    spec = {**BASE, "controllers": ["pac"], "grid": [{"key": "update_sign", "values": ["proof", "as_printed"]}],
            "random": [{"key": "kn", "dist": "uniform", "low": 0.5, "high": 2.0}], "draws": 3}
    run_sweep(parse_spec(spec), tmp_path, workers=1)
    md = write_sweep_report(tmp_path, x="update_sign", y="kn").read_text()
    assert "Every run as a point" in md and (tmp_path / "fig" / "map.png").exists()
    with pytest.raises(ParameterError, match="--y: must differ"):
        write_sweep_report(tmp_path, x="kn", y="kn")
    spec_file = tmp_path / "bad.toml"
    spec_file.write_text(_toml({**BASE, "grid": [{"key": "plant_error", "values": [0.1]}]}))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "use [model_error] to vary" in capsys.readouterr().err  # rich markup does not eat the brackets


def test_a_linspace_over_an_integer_setting_gives_integers():
    from adaptarm.sweeps.spec import Expansion

    spec = parse_spec({**BASE, "controllers": ["pac"], "grid": [{"key": "substeps", "linspace": [1, 3, 3]}]})
    exp = Expansion(spec)
    values = [exp.run(i).overrides["substeps"] for i in range(exp.n_runs)]
    assert values == [1, 2, 3] and all(type(v) is int for v in values)
    for i in range(exp.n_runs):
        exp.scenario.settings(exp.run(i).overrides)  # strict settings accept them
