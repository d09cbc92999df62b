"""The sweep report (issue 21, item 10): a colour scale per panel, the requirement's boundary, units,
per-joint errors shown per joint, replay commands that fit the page and set the same values, paths
relative to the sweep folder, a readable Monte-Carlo header, and ``sweep-report --json``; and (item 11)
the HTML's interactive maps: offline, beside their PNGs, holding the table's values.

The sweep folders here are written directly (a table whose metrics are known functions of the varied
settings), so that every figure and number of the report has a reference value; the report of real
sweeps is tested in ``test_sweeps.py``.
"""

import base64
import json
import math
import os
import re
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import parse_assignments
from adaptarm.sweeps import Expansion, parse_spec
from adaptarm.sweeps.execute import frame, replay_command
from adaptarm.sweeps.report import metric_column, metric_unit, sweep_report, wrap_command, write_sweep_report
from adaptarm.sweeps.spec import spec_hash

PLANAR3 = Path(__file__).resolve().parents[1] / "src" / "adaptarm" / "models" / "urdf" / "planar3.urdf"
GRID = {"scenario": "thesis-ch4", "controllers": ["sac", "bac", "pac"], "seed": 3,
        "settings": {"t_final": 1.0, "delta_min": -0.95, "delta_max": 0.6},
        "grid": [{"key": "delta[0]", "values": [-0.5, 0.0, 0.5]}, {"key": "delta[1]", "values": [-0.4, 0.4]}],
        "metric": "max_error_deg", "requirement": {"max_error_deg": 2.0}}
SCALE = {"sac": 100.0, "bac": 1.0, "pac": 1.5}  # SAC two orders of magnitude above BAC and PAC


def _errors(planned):
    """Known metrics: joint 1's peak error 1 + delta[0] (+1 deg on joint 2), times the controller's scale."""
    d0 = planned.varied.get("delta[0]", 0.0)
    peak1 = (1.0 + d0) * SCALE[planned.controller]
    values = {"max_error_deg1": peak1, "max_error_deg2": peak1 + 1.0, "rms_error_deg1": peak1 / 2, "rms_error_deg2": 0.25,
              "ise1": 0.1, "ise2": 0.2, "ist1": 1.0, "ist2": 1.0, "ist_applied1": 1.0, "ist_applied2": 1.0,
              "average_error_deg": 1.0, "rms_norm_error_deg": 1.0}
    for name in ("bound_enforcements", "saturation_fraction", "rate_limit_fraction", "joint_limit_fraction",
                 "delta_hat_final"):
        values.update({f"{name}1": 0.0, f"{name}2": 0.0})
    return values


def fake_sweep(folder: Path, spec_data: dict, metrics=_errors, diverged=lambda planned: False) -> Path:
    """A finished sweep folder (``sweep.json`` and ``runs.parquet``) whose metrics are ``metrics(run)``."""
    spec = parse_spec(spec_data)
    exp = Expansion(spec)
    rows = []
    for i in range(exp.n_runs):
        planned = exp.run(i)
        row = {"run": i, "point": planned.point, "draw": planned.draw, "controller": planned.controller,
               "diverged": False, "diverged_time": math.nan, "diverged_signal": "", "error": "", "engine": "compiled",
               "wall_time_s": 0.01, "command": replay_command(exp.scenario.name, planned), **planned.varied}
        if diverged(planned):
            row.update(diverged=True, diverged_time=0.5, diverged_signal="dq1")
        else:
            row.update(metrics(planned))
        rows.append(row)
    folder.mkdir(parents=True, exist_ok=True)
    frame(exp, rows).to_parquet(folder / "runs.parquet", index=False)
    (folder / "sweep.json").write_text(json.dumps({"spec_hash": spec_hash(spec), "spec": spec.model_dump(mode="json"),
                                                   "n_runs": exp.n_runs, "chunk_size": spec.chunk_size}))
    return folder


@pytest.fixture
def figures(monkeypatch):
    """The figures the report draws, by file name (kept open for inspection)."""
    import adaptarm.sweeps.report as report

    drawn = {}
    monkeypatch.setattr(report, "save_figure", lambda fig, path: drawn.__setitem__(Path(path).name, fig))
    return drawn


def _panels(fig):
    """The map's data panels (not the colour bars), with their colour scales, by title."""
    return {ax.get_title(): ax for ax in fig.axes if ax.get_title()}


def test_every_panel_has_its_own_colour_scale_and_per_joint_errors_are_not_summed(tmp_path, figures):
    summary = sweep_report(fake_sweep(tmp_path / "s", GRID))
    panels = _panels(figures["map.png"])
    assert sorted(panels) == sorted(f"{c}, joint {j}" for c in ("SAC", "BAC", "PAC") for j in (1, 2))  # a row per joint
    for c, scale in SCALE.items():
        mesh = panels[f"{c.upper()}, joint 1"].collections[0]
        expected = (0.5 * scale, 1.5 * scale)  # 1 + delta[0] over [-0.5, 0.5]: this panel's values, not all panels'
        assert (mesh.norm.vmin, mesh.norm.vmax) == pytest.approx(expected, rel=1e-12)
    # per joint, never summed: the peak error of joint 2 is joint 1's + 1 deg; ranked by the worst joint
    sac = next(e for e in summary["per_controller"] if e["controller"] == "sac")
    assert [j["max"] for j in sac["joints"]] == pytest.approx([150.0, 151.0], rel=1e-12)
    assert sac["max"] == pytest.approx(151.0, rel=1e-12)  # the worst joint's, not 301 (the sum)
    assert summary["metric"] == {"name": "max_error_deg", "unit": "deg", "per_joint": True, "aggregate": "max"}
    df = pd.read_parquet(tmp_path / "s" / "runs.parquet")
    np.testing.assert_allclose(metric_column(df, "max_error_deg"), df[["max_error_deg1", "max_error_deg2"]].max(axis=1))
    np.testing.assert_allclose(metric_column(df, "ise"), 0.3, rtol=1e-12)  # an integral: summed over the joints
    md = (tmp_path / "s" / "report.md").read_text()
    assert "### `max_error_deg` per joint" in md and "| SAC          |       2 |" in md


def test_units_on_the_axes_and_the_colour_bars(tmp_path, figures):
    sweep_report(fake_sweep(tmp_path / "s", {**GRID, "grid": [GRID["grid"][0], {"key": "rate_hz", "values": [500.0, 1000.0]}]}))
    fig = figures["map.png"]
    panel = _panels(fig)["PAC, joint 2"]
    assert panel.get_xlabel() == "delta[0] (joint 1)" and panel.get_ylabel() == "rate_hz [Hz]"
    bars = [ax.get_ylabel() for ax in fig.axes if not ax.get_title()]
    assert "max_error_deg, joint 2 [deg]" in bars and len(bars) == 6  # one colour bar per panel
    assert figures["distribution.png"].axes[0].get_xlabel().endswith("[deg]")
    assert metric_unit("ise1") == "rad^2 s" and metric_unit("window_max_error_deg2") == "deg"


def test_the_requirement_boundary_lies_between_the_points_that_meet_it_and_those_that_do_not(tmp_path, figures):
    # PAC's peak error 1.5 (1 + delta[0]) <= 2 deg on both joints only where delta[0] = -0.5: the boundary
    # is the cell edge half-way to delta[0] = 0, at x = -0.25, over both rows of the grid
    sweep_report(fake_sweep(tmp_path / "s", GRID))
    panels = _panels(figures["map.png"])
    from matplotlib.collections import LineCollection

    lines = [c for c in panels["PAC, joint 1"].collections if isinstance(c, LineCollection)]
    assert len(lines) == 1
    segments = np.array(lines[0].get_segments())
    np.testing.assert_allclose(segments[:, :, 0], -0.25, atol=1e-12)  # vertical, at the edge
    assert sorted(segments[:, :, 1].ravel().tolist()) == pytest.approx([-0.8, 0.0, 0.0, 0.8], abs=1e-12)
    # SAC meets it nowhere, BAC (peak 0.5..1.5 + 1 on joint 2) everywhere but delta[0] = 0.5: said or drawn
    assert any("met nowhere" in t.get_text() for t in panels["SAC, joint 1"].texts)
    assert [c for c in panels["BAC, joint 1"].collections if isinstance(c, LineCollection)]


def test_replay_commands_fit_the_page_and_set_exactly_the_same_values(tmp_path):
    spec = {"scenario": "qarm-deficiency60", "controllers": ["pac"], "seed": 5, "draws": 3,
            "settings": {"t_final": 1.0}, "random": [{"key": "rate_hz", "dist": "loguniform", "low": 200.0, "high": 1000.0}],
            "model_error": {"relative": 0.2}}
    exp = Expansion(parse_spec(spec))
    command = replay_command(exp.scenario.name, exp.run(1))
    assert len(command) > 500  # 18 parameter errors at full precision on one line
    wrapped = wrap_command(command)
    assert max(len(line) for line in wrapped.splitlines()) <= 100
    one, many = shlex.split(command), shlex.split(wrapped)
    assert many[:4] == one[:4] == ["adaptarm", "run", "qarm-deficiency60", "--controller"]

    def assignments(argv):
        return parse_assignments([argv[i + 1] for i, a in enumerate(argv) if a == "--set"])

    assert assignments(many) == assignments(one) == exp.run(1).overrides  # the very same floats
    folder = fake_sweep(tmp_path / "mc", spec, metrics=lambda p: _errors(p) | {"ise1": p.varied["rate_hz"] / 1e3})
    md = write_sweep_report(folder).read_text()
    block = md.split("```sh\n", 1)[1].split("```", 1)[0]
    assert block.count("adaptarm run") == 3 and max(len(line) for line in block.splitlines()) <= 100


def test_a_readable_monte_carlo_header_and_a_model_error_column_instead_of_eighteen(tmp_path):
    spec = {"scenario": "qarm-deficiency60", "controllers": ["sac", "pac"], "seed": 5, "draws": 4,
            "settings": {"t_final": 1.0}, "random": [{"key": "rate_hz", "dist": "loguniform", "low": 200.0, "high": 1000.0}],
            "model_error": {"relative": 0.2}, "requirement": {"max_error_deg": 3.0}}
    md = write_sweep_report(fake_sweep(tmp_path / "mc", spec)).read_text()
    header = md.split("## Per controller")[0]
    assert "{" not in header and "'relative'" not in header and "None" not in header  # no Python dict repr
    assert "`rate_hz`: log-uniform in [200, 1000] Hz (a draw per run)" in header
    assert "each of the 18 uncertain plant parameters" in header and "uniform in +-20 %" in header
    assert "`max_error_deg` <= 3 deg on every joint" in header and "4 draws per point" in header
    worst = md.split("worst runs")[1].split("Replay")[0]
    assert "largest plant error" in worst and "plant_error.m3" not in worst  # one column, not 18
    assert "## `max_error_deg` over `rate_hz`" not in md  # the spec's metric is ise: its plot against rate_hz
    assert "## `ise` over `rate_hz`" in md and "Every run as a point" in md


def test_paths_are_relative_to_the_sweep_folder(tmp_path):
    arm = tmp_path / "arms" / "planar3.urdf"
    arm.parent.mkdir()
    arm.write_bytes(PLANAR3.read_bytes())
    spec = {"scenario": f"urdf:{arm}", "controllers": ["pac"], "settings": {"t_final": 1.0},
            "grid": [{"key": "delta[0]", "values": [-0.5, -0.2]}], "metric": "ise"}

    def metrics(planned):
        return {f"{name}{j}": 1.0 for name in ("ise", "ist", "ist_applied", "rms_error_deg", "max_error_deg",
                                               "bound_enforcements", "saturation_fraction", "rate_limit_fraction",
                                               "joint_limit_fraction", "delta_hat_final") for j in (1, 2, 3)} | \
            {"average_error_deg": 1.0, "rms_norm_error_deg": 1.0}

    folder = fake_sweep(tmp_path / "out" / "sweep-urdf", spec, metrics=metrics)
    summary = sweep_report(folder)
    md = (folder / "report.md").read_text()
    html = (folder / "report.html").read_text()
    assert str(tmp_path) not in md and str(tmp_path) not in html and str(tmp_path) not in json.dumps(summary["worst"])
    shown = summary["scenario"]
    assert shown == "urdf:../../arms/planar3.urdf" and md.startswith(f"# Sweep report: {shown}\n")
    assert os.path.normpath(folder / shown[len("urdf:"):]) == str(arm)  # from the folder, the same file
    assert [shlex.split(w["command"])[2] for w in summary["worst"]] == [shown, shown]
    assert md.count(f"adaptarm run {shown} --controller pac") == 2


def test_sweep_report_json_prints_the_summary_on_stdout_alone(tmp_path, capsys):
    folder = fake_sweep(tmp_path / "s", GRID, diverged=lambda p: p.controller == "sac" and p.varied["delta[0]"] == 0.5)
    assert main(["sweep-report", str(folder), "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)  # one JSON object, nothing else
    assert summary["report"] == str(folder / "report.md") and summary["figures"] == [
        str(folder / "fig" / "map.png"), str(folder / "fig" / "distribution.png")]
    sac = summary["per_controller"][0]
    assert (sac["controller"], sac["runs"], sac["diverged"]) == ("sac", 6, 2)
    assert sac["meets_requirement_fraction"] == 0.0 and summary["requirement"] == {"max_error_deg": 2.0}
    pac = summary["per_controller"][2]
    assert pac["meets_requirement_fraction"] == pytest.approx(2 / 6, rel=1e-12)
    assert [j["median"] for j in pac["joints"]] == pytest.approx([1.5, 2.5], rel=1e-12)
    assert summary["worst"][0]["controller"] == "sac" and summary["worst"][0]["joints"] == pytest.approx([100.0, 101.0])
    assert "report:" not in captured.out
    assert main(["sweep-report", str(folder)]) == 0 and "report:" in capsys.readouterr().out


@pytest.mark.parametrize("bound", ["-1", "-0.5"])
def test_a_negative_requirement_is_refused_naming_it(tmp_path, capsys, bound):
    folder = fake_sweep(tmp_path / "s", GRID)
    assert main(["sweep-report", str(folder), "--require", f"max_error_deg={bound}"]) == 2
    err = capsys.readouterr().err
    assert "--require" in err and ">= 0" in err and "Traceback" not in err
    with pytest.raises(ParameterError, match=r"requirement\.max_error_deg: .*greater than or equal to 0"):
        parse_spec({**GRID, "requirement": {"max_error_deg": float(bound)}})


# -- the interactive maps of the HTML report (issue 21, item 11) -----------------------------------------

PREFIX = "adaptarmFigure(document.currentScript, "


def _figure(path: Path) -> dict:
    """The plotly figure a ``.plotly.js`` data file hands to the page's loader."""
    script = path.read_text()
    assert script.startswith(PREFIX) and script.endswith(");\n")
    return json.loads(script[len(PREFIX):-3])


def _decode(values) -> np.ndarray:
    """An array as plotly writes it: a list, or a typed array (base64 ``bdata``, ``dtype``, ``shape``)."""
    if isinstance(values, dict):
        array = np.frombuffer(base64.b64decode(values["bdata"]), dtype=np.dtype(values["dtype"]))
        return array.reshape([int(n) for n in str(values.get("shape", len(array))).split(",")])
    return np.asarray(values, dtype=float)


def test_the_html_map_is_interactive_offline_and_the_png_stays(tmp_path):
    folder = fake_sweep(tmp_path / "s", GRID)
    summary = sweep_report(folder)
    html = (folder / "report.html").read_text()
    scripts = re.findall(r"<script src='([^']*)'>", html)
    assert scripts == ["plotly.min.js"]  # a local file, no CDN: the page works offline
    js = (folder / "plotly.min.js").read_bytes()
    assert len(js) > 1_000_000 and b"plotly.js" in js[:2000]  # plotly.js itself, from the plotly package
    boxes = re.findall(r'<div class="interactive" data-src="([^"]+)" id="[^"]+"><div class="plot"></div><img alt="map" '
                       r'src="([^"]+)"', html)
    assert boxes == [("fig/map.plotly.js", "fig/map.png")]  # the PNG inside its box: shown without JavaScript
    assert (folder / "fig" / "map.plotly.js").is_file() and summary["interactive"] == [str(folder / "fig" / "map.plotly.js")]
    md = (folder / "report.md").read_text()
    assert "![map](fig/map.png)" in md and ".plotly.js" not in md  # the Markdown shows the PNG
    # written once: a second report keeps the very file (the asset cache; a rewrite is a new inode)
    before = (folder / "plotly.min.js").stat()
    sweep_report(folder, metric="rms_error_deg")
    after = (folder / "plotly.min.js").stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)


def test_the_interactive_map_holds_the_tables_values_with_units_in_the_hover(tmp_path):
    def metrics(planned):  # joint 2's peak error depends on delta[1] too: a map flipped or transposed shows
        values = _errors(planned)
        return values | {"max_error_deg2": values["max_error_deg2"] + 0.25 * planned.varied["delta[1]"]}

    folder = fake_sweep(tmp_path / "s", GRID, metrics=metrics)
    sweep_report(folder)
    df = pd.read_parquet(folder / "runs.parquet")
    fig = _figure(folder / "fig" / "map.plotly.js")
    maps = [t for t in fig["data"] if t["type"] == "heatmap"]
    titles = [a["text"] for a in fig["layout"]["annotations"]][:len(maps)]
    assert titles == [f"{c}, joint {j}" for j in (1, 2) for c in ("SAC", "BAC", "PAC")]  # the PNG's rows and columns
    for trace, title in zip(maps, titles, strict=True):
        controller, joint = title.split(", joint ")
        table = df[df["controller"] == controller.lower()].pivot(index="delta[1]", columns="delta[0]",
                                                                  values=f"max_error_deg{joint}")
        np.testing.assert_allclose(_decode(trace["x"]), table.columns.to_numpy(float), rtol=0, atol=0)
        np.testing.assert_allclose(_decode(trace["y"]), table.index.to_numpy(float), rtol=0, atol=0)
        np.testing.assert_allclose(_decode(trace["z"]), table.to_numpy(float), rtol=1e-12)  # one draw: the run's value
        runs = df[df["controller"] == controller.lower()].pivot(index="delta[1]", columns="delta[0]", values="run")
        assert [[t.split(";")[0] for t in row] for row in trace["text"]] == [[f"run {r}" for r in row]
                                                                             for row in runs.to_numpy(int)]
        assert trace["hovertemplate"].startswith("delta[0] (joint 1) %{x:.4g}<br>delta[1] (joint 2) %{y:.4g}<br>"
                                                 f"max_error_deg, joint {joint} [deg] %{{z:.4g}}")
    # the requirement (max_error_deg <= 2 deg on each joint): a contour of each joint's panel at 2
    contours = [t for t in fig["data"] if t["type"] == "contour"]
    assert len(contours) == 6 and {(t["contours"]["start"], t["contours"]["end"]) for t in contours} == {(2.0, 2.0)}


def test_a_random_dimension_maps_every_run_that_did_not_diverge_as_a_point(tmp_path):
    spec = {"scenario": "thesis-ch4", "controllers": ["sac", "pac"], "seed": 5, "draws": 4, "settings": {"t_final": 1.0},
            "grid": [{"key": "delta[0]", "values": [-0.5, 0.0, 0.5]}],
            "random": [{"key": "rate_hz", "dist": "loguniform", "low": 200.0, "high": 1000.0}], "metric": "ise"}
    folder = fake_sweep(tmp_path / "s", spec, metrics=lambda p: _errors(p) | {"ise1": p.varied["rate_hz"] / 1e3},
                        diverged=lambda p: p.controller == "sac" and p.varied["delta[0]"] == 0.5)
    sweep_report(folder)
    df = pd.read_parquet(folder / "runs.parquet")
    fig = _figure(folder / "fig" / "map.plotly.js")
    points = [t for t in fig["data"] if t["type"] == "scatter"]
    assert len(points) == 2 and fig["layout"]["yaxis"]["type"] == "log"  # rate_hz is drawn log-uniformly
    for trace, c in zip(points, ("sac", "pac"), strict=True):
        kept = df[(df["controller"] == c) & ~df["diverged"]]
        assert len(kept) == (8 if c == "sac" else 12)  # SAC's 4 diverged runs are left out
        assert trace["text"] == [f"run {r}" for r in kept["run"]]
        np.testing.assert_allclose(_decode(trace["marker"]["color"]), kept["ise1"] + kept["ise2"], rtol=1e-12)
        np.testing.assert_allclose(_decode(trace["y"]), kept["rate_hz"], rtol=1e-12)
    assert "[rad^2 s]" in points[0]["marker"]["colorbar"]["title"]["text"]
