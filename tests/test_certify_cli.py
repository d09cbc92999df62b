"""Issue 20: ``adaptarm certify`` (exit codes 0/1/2, certificate.json) and ``adaptarm verify --certificate``.

Small error boxes keep each certificate under a second or two; the verify runs use a 1 s horizon.
"""

import json

import numpy as np
import pytest

from adaptarm.certify.certificate import FORMAT, Certificate, certify, load_certificate
from adaptarm.certify.check import first_exit
from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario

FAST_REGION = ["--set", "region.e=0.01", "--set", "region.r=0.02"]
GOOD = ["--set", "rho=4.1", "--set", "q0=0,0"]  # rho above the certified bound; the run starts on the trajectory


def _certify(capsys, *args):
    code = main(["certify", "thesis-ch4", "--controller", "pac", *args])
    return code, capsys.readouterr()


@pytest.fixture(scope="module")
def good_cert(tmp_path_factory):
    folder = tmp_path_factory.mktemp("good")
    assert main(["certify", "thesis-ch4", "--controller", "pac", *GOOD, "--set", "region.e=0.05", "--set", "region.r=0.2",
                 "--out", str(folder)]) == 0
    return folder / "certificate.json"


def test_certificate_round_trip(tmp_path):
    cert = certify("thesis-ch4", "pac", settings={"rho": 4.1}, region={"e": 0.01, "r": 0.02}, samples=300, starts=4)
    path = cert.write(tmp_path)
    back = load_certificate(path)
    assert back.to_dict() == json.loads(path.read_text())
    assert back.to_dict() == json.loads(json.dumps(cert.to_dict()))
    assert back.region == cert.region and back.premises == cert.premises and back.certified
    data = json.loads(path.read_text())
    assert data["format"] == FORMAT and set(data["versions"]) >= {"adaptarm", "python-flint", "numpy", "scipy"}
    assert data["gains"]["rho"] == 4.1 and data["scenario"] == "thesis-ch4" and data["region"]["e"] == [[-0.01, 0.01]] * 2
    assert not list(tmp_path.glob(".*.tmp"))  # written through a temporary file, none left
    with pytest.raises(ParameterError, match="certificate"):
        Certificate.from_dict({**data, "premises": [{"name": "x"}]})
    with pytest.raises(ParameterError, match="not an adaptarm certificate"):
        Certificate.from_dict({"format": "other"})


def test_certify_exits_0_when_every_premise_is_certified(tmp_path, capsys):
    code, out = _certify(capsys, *GOOD, *FAST_REGION, "--out", str(tmp_path))
    assert code == 0, out.err
    assert "verdict: certified" in out.out and "discrete_margin" in out.out
    data = json.loads((tmp_path / "certificate.json").read_text())
    assert data["verdict"] == "certified" and data["open_premises"] == []
    assert {p["name"]: p["status"] for p in data["premises"]}["ratio_3_29"] == "certified"


def test_certify_exits_1_and_names_the_failing_premise_under_the_thesis_gains(tmp_path, capsys):
    code, out = _certify(capsys, *FAST_REGION, "--out", str(tmp_path), "--json")
    assert code == 1
    data = json.loads(out.out)
    assert data["verdict"] == "not certified" and data["open_premises"] == ["ratio_3_29: fails"]
    assert data["path"] == str(tmp_path / "certificate.json")


def test_certify_exits_1_for_a_sampled_certificate(tmp_path, capsys):
    # the QArm shoulder-elbow has no interval form of X or M: their figures are sampled, never called certified
    code = main(["certify", "qarm-deficiency60", "--controller", "pac", *FAST_REGION, "--out", str(tmp_path), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 1 and data["ratio_bound"]["status"] == "sampled, not certified"
    statuses = {p["name"]: p["status"] for p in data["premises"]}
    assert statuses["lyapunov_pd"] == "sampled, not certified" and "certified" not in statuses["ratio_3_29"].split(", ")
    assert all(f"{name}: {statuses[name]}" in data["open_premises"] for name in ("ratio_3_29", "lyapunov_pd"))


def test_certify_reads_a_region_file(tmp_path, capsys):
    toml = tmp_path / "region.toml"
    toml.write_text("[region]\ne = 0.01\nr = [0.02, 0.03]\n")
    code, out = _certify(capsys, *GOOD, "--region", str(toml), "--set", "region.e=0.005", "--out", str(tmp_path), "--json")
    data = json.loads(out.out)
    assert code == 0 and data["region"]["e"] == [[-0.005, 0.005]] * 2 and data["region"]["r"] == [[-0.02, 0.02], [-0.03, 0.03]]


@pytest.mark.parametrize(("args", "named"), [
    (["--set", "region.e=0"], "region.e"),
    (["--set", "region.qd=[[1,0],[0,1]]"], "region.qd[0]"),
    (["--set", "region.delta_hat=[[-0.9,-0.5],[-0.77,-0.5]]"], "region.delta_hat[0]"),
    (["--set", "region.nope=1"], "region.nope"),
    (["--controller", "pd"], "--controller"),
    (["--rel-tol", "nan"], "--rel-tol"),
])
def test_certify_bad_input_exits_2_naming_the_key(tmp_path, capsys, args, named):
    code = main(["certify", "thesis-ch4", *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err
    assert not (tmp_path / "certificate.json").exists()


# -- verify --certificate -------------------------------------------------------------------------------

def _verify(capsys, cert, *args):
    code = main(["verify", "thesis-ch4", "--controller", "pac", "--horizon", "1", "--json", "--certificate", str(cert), *args])
    out = capsys.readouterr()
    return code, {c["name"]: c for c in json.loads(out.out)["checks"]} if out.out else {}, out.err


def test_a_run_inside_the_region_passes_the_certificate_checks(good_cert, capsys):
    code, checks, _ = _verify(capsys, good_cert, *GOOD)
    mine = {k: v for k, v in checks.items() if k.startswith("certificate_")}
    assert set(mine) == {"certificate_region", "certificate_verdict", "certificate_ratio_3_29", "certificate_effectiveness",
                         "certificate_lyapunov_pd"}
    assert all(c["passed"] for c in mine.values()), mine
    assert mine["certificate_ratio_3_29"]["value"] <= 4.1


def test_a_run_leaving_a_tiny_region_is_reported_with_time_and_coordinate(tmp_path, capsys):
    assert main(["certify", "thesis-ch4", "--controller", "pac", *GOOD, "--set", "region.e=0.0005", "--set", "region.r=0.002",
                 "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    code, checks, _ = _verify(capsys, tmp_path / "certificate.json", *GOOD)
    region = checks["certificate_region"]
    assert code == 1 and not region["passed"] and "does not apply from then on" in region["detail"]
    # the same exit found independently from the run's own trace
    scenario = get_scenario("thesis-ch4")
    settings = scenario.settings({"rho": 4.1, "q0": [0, 0], "t_final": 1.0})
    res = scenario.run(settings, "pac")
    outside = (np.abs(res.e) > 0.0005).any(axis=1) | (np.abs(res.r) > 0.002).any(axis=1)
    k = int(np.flatnonzero(outside)[0])
    assert 0.0 < res.t[k] < 1.0 and region["value"] == pytest.approx(res.t[k], abs=1e-12)
    key = "e" if (np.abs(res.e[k]) > 0.0005).any() else "r"
    assert f"{key}[" in region["detail"] and f"t = {res.t[k]:.6g} s" in region["detail"]


def test_a_mismatched_certificate_is_refused(good_cert, capsys):
    code, _, err = _verify(capsys, good_cert, "--set", "rho=4.0", "--set", "q0=0,0")
    assert code == 2 and "--certificate" in err and "rho" in err and "Traceback" not in err
    code = main(["verify", "thesis-ch4", "--controller", "bac", "--certificate", str(good_cert)])
    assert code == 2 and "is for controller 'pac'" in capsys.readouterr().err


def test_first_exit_finds_the_earliest_coordinate(good_cert):
    cert = load_certificate(good_cert)
    t = np.linspace(0.0, 1.0, 5)
    states = {k: np.tile([np.mean(iv) for iv in getattr(cert.region, k)], (5, 1)) for k in ("qd", "dqd", "ddqd", "e", "r", "delta")}
    assert first_exit(cert, t, states) == (None, "")
    states["e"][3, 0] = -0.06
    states["r"][2, 1] = 1.0  # r leaves first, although e comes first in the region's keys
    k, what = first_exit(cert, t, states)
    assert k == 2 and what.startswith("r[1] = 1 outside [-0.2, 0.2] at t = 0.5 s")
