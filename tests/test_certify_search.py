"""Issue 20, item 4: the gain search (``adaptarm.certify.search``, ``adaptarm certify --search``).

A tiny grid on a 1 s horizon and a small region keep each search to seconds: rho in {0.35 (the thesis's,
below the bound), 4.1, 20 (above it)} x kn in {0.5, 16}; rho = 20 with kn = 16 (kn rho^2 = 6400) fails the
discrete-time margin and its run diverges within milliseconds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from adaptarm.certify import premises as P
from adaptarm.certify.certificate import certify, load_certificate
from adaptarm.certify.search import FORMAT, INF, check_grid, cost_from_json, round_up, search_gains
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario

SETTINGS = {"t_final": 1.0}
REGION = {"e": 0.01, "r": 0.02}
GRID = {"rho": [0.35, 4.1, 20.0], "kn": [0.5, 16.0], "kr": [[0.55, 0.6]]}
FAST = {"samples": 300, "starts": 4}  # the sampled lower figure: informative only
BOUNDS: dict = {}  # one ratio bound for every search of this module (same mu, region, options)


def _search(**kwargs):
    args = {"settings": SETTINGS, "region": REGION, "grid": GRID, "bound_cache": BOUNDS, **FAST, **kwargs}
    return search_gains("thesis-ch4", "pac", **args)


@pytest.fixture(scope="module")
def result():
    return _search()


def _candidate(res, rho, kn):
    return next(c for c in res.candidates if c.gains["rho"] == rho and c.gains["kn"] == kn)


def test_the_certified_best_satisfies_every_premise_checked_again_from_scratch(result):
    best = result.best_certified
    assert best is not None and best.certified and best.simulated and math.isfinite(best.cost)
    # a fresh certificate of those gains (its own bound, not the search's), premise by premise
    cert = certify("thesis-ch4", "pac", settings={**SETTINGS, **best.gains}, region=REGION, **FAST)
    assert cert.certified
    for p in cert.premises:
        if p.required:
            assert p.status in (P.CERTIFIED, P.NOT_APPLICABLE), (p.name, p.status, p.detail)
    upper = cert.ratio_bound["upper"]
    assert upper is not None and best.gains["rho"] >= upper  # (3.29) with a constant rho: rho >= S
    assert P.gain_condition(np.asarray(best.gains["kr"]), np.array([1.5, 1.5]), best.gains["kn"]).status == P.CERTIFIED
    assert result.certificate is not None and result.certificate.gains["rho"] == best.gains["rho"]


def test_certified_means_every_required_premise_certified_and_nothing_less(result):
    for c in result.candidates:
        required = {name: p["status"] for name, p in c.premises.items() if p["required"]}
        assert c.certified == all(s in (P.CERTIFIED, P.NOT_APPLICABLE) for s in required.values()), c
        assert c.certified == (not c.open_premises)
    thesis = result.reference
    assert thesis is not None and thesis.gains["rho"] == 0.35 and thesis.gains["kn"] == 0.5
    assert not thesis.certified and "ratio_3_29: fails" in thesis.open_premises
    assert _candidate(result, 20.0, 16.0).open_premises == ("discrete_margin: fails",)


def test_the_best_of_all_costs_no_more_than_the_certified_best_and_is_the_minimum(result):
    best, cert = result.best_overall, result.best_certified
    assert best is not None and cert is not None and best.cost <= cert.cost
    finite = [c.cost for c in result.candidates if c.simulated and math.isfinite(c.cost)]
    assert best.cost == min(finite)
    assert cert.cost == min(c.cost for c in result.candidates if c.certified and c.simulated and math.isfinite(c.cost))
    price = result.price()
    assert price["difference"] == pytest.approx(cert.cost - best.cost, abs=0.0)


def test_the_cost_is_the_summed_ise_of_the_run(result):
    c = _candidate(result, 4.1, 0.5)
    run = get_scenario("thesis-ch4").run(get_scenario("thesis-ch4").settings({**SETTINGS, **c.gains}), "pac")
    assert c.cost == pytest.approx(float(np.sum(run.metrics.ise)), rel=1e-12)
    assert c.metrics["ise"] == pytest.approx(list(run.metrics.ise), rel=1e-12)


def test_a_diverging_candidate_costs_inf_and_says_so(result, tmp_path):
    c = _candidate(result, 20.0, 16.0)
    assert c.simulated and math.isinf(c.cost) and "diverged at t =" in c.outcome and "cost inf" in c.outcome
    assert result.best_overall is not c
    path = result.write(tmp_path)
    data = json.loads(path.read_text())
    row = next(r for r in data["candidates"] if r["index"] == c.index)
    assert row["cost"] == INF and math.isinf(cost_from_json(row["cost"]))


def test_search_json_and_the_best_certificate_are_written_whole(result, tmp_path):
    path = result.write(tmp_path)
    data = json.loads(path.read_text())
    assert data["format"] == FORMAT and data["candidates_total"] == 6 and data["candidates_run"] == 6
    assert data["best_certified"]["gains"] == result.best_certified.gains
    assert data["cost"]["name"] == "ise" and data["seed"] == 0 and data["grid"]["kn"] == [0.5, 16.0]
    cert = load_certificate(tmp_path / "certificate.json")
    assert cert.certified and cert.gains["rho"] == result.best_certified.gains["rho"]
    assert not list(tmp_path.glob(".*.tmp"))


def test_the_best_on_the_grid_edge_is_noted(result):
    best = result.best_certified
    assert best.gains["rho"] == 20.0  # the largest rho, with the damping kn rho^2 the margin allows
    assert any("rho = 20.0 is the last value of its grid" in n for n in result.notes)
    assert any("start outside the region" in n for n in result.notes)  # thesis-ch4 starts 0.5 rad away


def test_a_budget_runs_the_thesis_gains_and_a_seeded_share_of_each_kind():
    a = _search(budget=3, seed=5)
    b = _search(budget=3, seed=5)
    ran = [c for c in a.candidates if c.simulated]
    assert len(ran) == 3 and a.reference.simulated
    assert [c.index for c in ran] == [c.index for c in b.candidates if c.simulated]  # seeded
    assert sum(c.certified for c in ran) >= 1 and any(not c.certified for c in ran if not c.reference)
    assert "3 of 6 grid points run (budget 3, seed 5)" in a.notes[0]
    assert all(math.isnan(c.cost) and c.outcome.startswith("not run") for c in a.candidates if not c.simulated)


def test_round_up_never_rounds_below():
    assert round_up(4.017419444395628) == 4.02 and round_up(4.02) == 4.02 and round_up(0.0012341) == 0.00124
    for x in np.random.default_rng(0).uniform(0.01, 100.0, 200):
        assert round_up(float(x)) >= x


@pytest.mark.parametrize(("grid", "where"), [
    ({"foo": [1.0]}, "grid.foo"), ({"delta_min": [-0.8]}, "grid.delta_min"), ({"kn": []}, "grid.kn"),
    ({"kn": [1.0, 1.0]}, "grid.kn"), ({"kn": [-1.0]}, "grid.kn"),
    ({"rho": [[1.0, 2.0]]}, "grid.rho"), ({"kn": [float("nan")]}, "grid.kn"), ({"kn": "auto"}, "grid.kn"),
])
def test_a_bad_grid_is_refused_naming_the_gain(grid, where):
    with pytest.raises(ParameterError) as info:
        check_grid(grid, "pac", ["rho", "kn", "kr", "mu", "gamma_phi", "gamma_delta", "delta_min"])
    assert info.value.parameter == where
    if where in ("grid.foo", "grid.delta_min"):
        assert "unknown gain" in info.value.message and "searchable gains: mu, rho, kn" in info.value.message


def test_bad_arguments_are_refused_before_any_work():
    for kwargs, where in (({"budget": 0}, "budget"), ({"cost": "nope"}, "cost"), ({"workers": 0}, "workers"),
                          ({"seed": -1}, "seed"), ({"settings": {"zeta": [1, 1, 1, 1]}}, "zeta"),
                          ({"settings": {"kn": 1.0}}, "kn")):  # kn is also searched
        with pytest.raises(ParameterError) as info:
            search_gains("thesis-ch4", "pac", grid=GRID, **kwargs)
        assert info.value.parameter == where
    with pytest.raises(ParameterError, match="SAC estimates no effectiveness"):
        search_gains("thesis-ch4", "sac", grid={"gamma_delta": [1.0]})


# -- the command line ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "named"), [
    (["--search", "--budget", "0"], "--budget"),
    (["--search", "--grid", "foo=1,2"], "--grid foo"),
    (["--search", "--grid", "kn=-1"], "--grid kn"),
    (["--search", "--grid", "kn"], "--grid"),
    (["--search", "--cost", "nope"], "--cost"),
    (["--budget", "5"], "--budget"),  # without --search
    (["--grid", "kn=1"], "--grid"),
])
def test_bad_search_input_exits_2_naming_it(args, named, capsys, tmp_path):
    code = main(["certify", "thesis-ch4", "--controller", "pac", *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert f"error: {named}" in " ".join(err.split())


def test_the_command_prints_both_bests_and_writes_search_json(capsys, tmp_path):
    code = main(["certify", "thesis-ch4", "--controller", "pac", "--search", "--set", "t_final=1", "--set", "region.e=0.01",
                 "--set", "region.r=0.02", "--grid", "rho=0.35,4.1", "--grid", "kn=0.5", "--grid", "kr=[[0.55,0.6]]",
                 "--out", str(tmp_path)])
    out = " ".join(capsys.readouterr().out.split())
    assert code == 0
    assert "best certified" in out and "best of all" in out and "scenario's gains" in out and "what certainty costs" in out
    data = json.loads((tmp_path / "search.json").read_text())
    assert data["best_certified"]["gains"]["rho"] == 4.1 and data["reference"]["certified"] is False
    assert (tmp_path / "certificate.json").exists() and list(tmp_path.glob("sweep-*/runs.parquet"))


def test_the_command_exits_1_when_no_candidate_is_certified(capsys, tmp_path):
    (tmp_path / "certificate.json").write_text("{}")  # left by an earlier search: not this one's
    code = main(["certify", "thesis-ch4", "--controller", "pac", "--search", "--set", "t_final=0.2", "--set", "region.e=0.01",
                 "--set", "region.r=0.02", "--grid", "rho=0.35", "--grid", "kn=0.5,1", "--grid", "kr=[[0.55,0.6]]",
                 "--out", str(tmp_path)])
    out = " ".join(capsys.readouterr().out.split())
    assert code == 1 and "no candidate is certified" in out and "ratio_3_29: fails" in out
    assert json.loads((tmp_path / "search.json").read_text())["best_certified"] is None
    assert not (tmp_path / "certificate.json").exists()
