"""The main report's layout: contents, the run's identity, equations, legends off the data, readable
chapter 5 panels, interactive figures that work offline, user text escaped."""

from __future__ import annotations

import base64
import json
import re
import subprocess
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from adaptarm import __version__
from adaptarm.reports import render
from adaptarm.reports.ch5 import plot_case
from adaptarm.reports.interactive import case_panels, heatmap_figure, result_panels, traces_figure
from adaptarm.reports.render import heading_slug, markdown_to_html, run_header, toc_markdown
from adaptarm.reports.reproduce import reproduce_thesis
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.result import SimulationResult


class Page(HTMLParser):
    """Ids, links, script sources and interactive boxes of an HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.ids: list[str] = []
        self.links: list[str] = []
        self.scripts: list[str] = []
        self.boxes: list[dict[str, str]] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        self.tags.append(tag)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag == "script" and "src" in a:
            self.scripts.append(a["src"])
        if "interactive" in a.get("class", "").split():
            self.boxes.append(a)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    paths = reproduce_thesis(root, sensitivity=False, chapter5=False, overrides={"t_final": 0.5})
    page = Page()
    page.feed(paths["html"].read_text())
    return root, paths, page


@pytest.fixture(scope="module")
def qarm_pac():
    scenario = get_scenario("qarm-deficiency60")
    return scenario.run(scenario.settings({"t_final": 1.0}), "pac")


def test_the_contents_link_every_heading_and_resolve_in_the_html(report):
    _, paths, page = report
    md = paths["markdown"].read_text()
    contents = md[md.index("## Contents"): md.index("# Thesis chapter 4")]
    headings = [line for line in md.splitlines() if re.match(r"#{1,3} ", line) and line != "## Contents"]
    entries = re.findall(r"^\s*- \[(.*)\]\(#([^)]*)\)$", contents, flags=re.M)
    assert [e[0] for e in entries] == [h.lstrip("#").strip() for h in headings[1:]]  # all but the title, in order
    anchors = [link[1:] for link in page.links if link.startswith("#")]
    assert len(anchors) == len(entries) and set(anchors) <= set(page.ids)  # no dead link in the HTML


def test_heading_anchors_follow_githubs_rule():
    assert heading_slug("Table 5.1: 40 % overdrive") == "table-51-40--overdrive"
    assert heading_slug("The thesis's torque rows") == "the-thesiss-torque-rows"
    toc = toc_markdown("# A\n## Figures\n### x\n## Figures\n```\n## not a heading\n```\n")
    assert "(#figures)" in toc and "(#figures-1)" in toc and "not a heading" not in toc
    html = markdown_to_html("## Figures\n\n## Figures\n")
    assert 'id="figures"' in html and 'id="figures-1"' in html  # the HTML's ids match GitHub's


def test_the_report_says_version_commit_and_date(report):
    _, paths, _ = report
    md = paths["markdown"].read_text()
    line = md.splitlines()[2]
    match = re.fullmatch(r"adaptarm (\S+), commit (unknown|[0-9a-f]{12}( \+ local changes)?), run on "
                         r"(\d{4}-\d\d-\d\d \d\d:\d\d) UTC\.", line)
    assert match and match.group(1) == __version__
    when = datetime.strptime(match.group(4), "%Y-%m-%d %H:%M").replace(tzinfo=UTC)
    assert abs((datetime.now(UTC) - when).total_seconds()) < 24 * 3600  # the date of this run, not a constant
    assert run_header(datetime(2026, 1, 2, 3, 4, tzinfo=UTC)).endswith("run on 2026-01-02 03:04 UTC.")


def test_the_commit_is_unknown_without_git_or_outside_adaptarms_checkout(monkeypatch, tmp_path):
    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(subprocess, "run", no_git)
    assert render.source_commit() == "unknown"
    monkeypatch.undo()

    def elsewhere(args, **kwargs):  # a checkout that is not the package's (adaptarm installed in a user's repo)
        return subprocess.CompletedProcess(args, 0, stdout=str(tmp_path) + "\n", stderr="")

    monkeypatch.setattr(subprocess, "run", elsewhere)
    assert render.source_commit() == "unknown"


def test_equations_are_latex_in_the_markdown_and_mathml_in_the_html(report):
    _, paths, page = report
    md, html = paths["markdown"].read_text(), paths["html"].read_text()
    assert r"$$\tau^*(t) = M(q_d) \, \ddot q_d" in md and "$e = q_d - q$" in md
    assert html.count('<math display="block"') >= 1 and html.count('<math display="inline"') >= 4
    assert "$$" not in html and "$e = q_d" not in html  # every equation converted
    out = markdown_to_html(r"a `$x$` b $\tau$ c", math=True)
    assert "<code>$x$</code>" in out and "<mi>τ</mi>" in out  # a $ in code stays a $
    assert "$x$" in markdown_to_html("cost $x$ and $y$")  # math off (user text): a $ is a $


def test_user_text_stays_escaped_with_equations_on():
    html = markdown_to_html("a <img src=x onerror=alert(1)> b $<script>alert(1)</script>$ c $\\href{javascript:x}{y}$",
                            math=True)
    assert "<img" not in html and "<script" not in html and "javascript" not in html.replace("&", "").split("<code>")[0]
    assert "&lt;img src=x onerror=alert(1)&gt;" in html
    for tag in re.findall(r"<(\w+)", html):
        assert tag in {"p", "code", "math", "mrow", "mi", "mo", "mn", "mtext", "msub", "msup", "mspace"}, tag


def test_interactive_figures_work_offline_beside_their_pngs(report):
    root, paths, page = report
    assert all(not re.match(r"[a-z]+:", s) for s in page.scripts)  # no CDN: every script is a local file
    assert page.scripts == ["plotly.min.js"] and (root / "plotly.min.js").stat().st_size > 1_000_000
    md = paths["markdown"].read_text()
    pngs = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md)
    assert len(pngs) == 9 and len(page.boxes) == 9  # every time-trace figure has its twin in the HTML
    for box, png in zip(page.boxes, pngs, strict=True):
        assert box["data-src"] == png.removesuffix(".png") + ".plotly.js" and (root / box["data-src"]).is_file()
        assert (root / png).is_file()  # the Markdown keeps its PNG


def _decode(values):
    if isinstance(values, dict):  # plotly's typed arrays
        return np.frombuffer(base64.b64decode(values["bdata"]), dtype=np.dtype(values["dtype"]))
    return np.asarray(values, dtype=float)


def test_an_interactive_figure_holds_the_runs_samples(report):
    root, _, _ = report
    script = (root / "ch4" / "figures" / "pac_tracking.plotly.js").read_text()
    assert script.startswith("adaptarmFigure(document.currentScript, ") and script.endswith(");\n")
    fig = json.loads(script[len("adaptarmFigure(document.currentScript, "): -3])
    res = SimulationResult.load(root / "ch4" / "runs" / "default-pac")
    q1 = next(t for t in fig["data"] if t["name"] == "q1")
    np.testing.assert_allclose(_decode(q1["y"]), np.degrees(res.q[:, 0]), rtol=2e-7, atol=1e-6)  # float32
    t = q1["x0"] + q1["dx"] * np.arange(len(_decode(q1["y"])))
    np.testing.assert_allclose(t, res.t, rtol=0, atol=1e-9)
    assert fig["layout"]["hovermode"] == "x unified"


def test_interactive_legends_sit_beside_the_panels(qarm_pac):
    fig = traces_figure(qarm_pac.t, case_panels(qarm_pac), "t")
    legends = [k for k in fig.layout.to_plotly_json() if k.startswith("legend")]
    assert len(legends) == len(case_panels(qarm_pac)) == 8  # angle, velocity, error, delta, 2 torques, 2 units
    for name in legends:
        assert fig.layout[name].x > 1.0  # right of the plotting area: never on the data
    assert {len(result_panels(qarm_pac, k)) for k in ("tracking", "torque")} == {4, 2}


def _drawn(fig):  # type: ignore[no-untyped-def]
    """Draw ``fig`` (its constrained layout placed) on an Agg canvas; its renderer."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(w, 0.0) * max(h, 0.0)


@pytest.mark.parametrize("which", ["case", "tracking", "torque", "estimates", "overview"])
def test_no_legend_covers_any_data_area(qarm_pac, which):
    fig = plot_case(qarm_pac, "t") if which == "case" else qarm_pac.plot(which)
    renderer = _drawn(fig)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            assert _overlap(box, ax.get_window_extent(renderer)) < 1.0, (which, ax.get_ylabel())


def test_the_chapter_5_panels_are_readable(qarm_pac):
    fig = plot_case(qarm_pac, "t")
    _drawn(fig)
    dpi = 110  # as the report saves them (render.figure_png)
    scale = dpi / fig.dpi
    data_axes = [ax for ax in fig.axes if ax.get_ylabel() and "PWM duty" not in ax.get_ylabel()]
    assert len(data_axes) == 8
    for ax in data_axes:
        box = ax.get_window_extent()
        assert box.width * scale >= 1100 and box.height * scale >= 150  # was about 480 x 200 px, two columns


def test_sweep_maps_have_one_colour_scale_each():
    x, y = np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0])
    z1, z2 = np.arange(6.0).reshape(2, 3), 100 + np.arange(6.0).reshape(2, 3)
    fig = heatmap_figure(x, y, [("BAC", z1, "RMS error [deg]"), ("PAC", z2, "RMS error [deg]")], xlabel="a", ylabel="b",
                         title="m", levels=[3.0])
    maps = [t for t in fig.data if t.type == "heatmap"]
    assert len(maps) == 2 and maps[0].colorbar.x != maps[1].colorbar.x  # a bar per panel, not one shared scale
    np.testing.assert_array_equal(maps[1].z, z2)
    assert sum(t.type == "contour" for t in fig.data) == 2


def test_the_validation_report_is_unchanged_by_equations(tmp_path):
    """A report that quotes users (validate) keeps math off: a $ in a file name is a $."""
    html = markdown_to_html("# Validation: run$1$.csv")
    assert "run$1$.csv" in html and "<math" not in html


def test_a_report_path_is_linked_relative(report):
    root, paths, _ = report
    assert str(root) not in paths["markdown"].read_text() and str(root) not in paths["html"].read_text()
    assert Path(paths["html"]).parent == root
