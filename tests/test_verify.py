"""``verify`` separates "does the simulation match the analysis" from "does the proof's conclusion hold",
exercises every update path it vouches for, and fails when an update law is mutated."""

import json

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.laws import kernels as K
from adaptarm.scenarios import get_scenario
from adaptarm.verification import run_verification
from adaptarm.verification.checks import update_path_check

HORIZON = 0.5
# The thesis's rho = 0.35 does not bound X along its own run ((3.29) fails; see
# test_thesis_rho_breaks_the_bounding_premise): the baseline that passes every check uses rho = 2.5.
PASSING = {"rho": 2.5}


def checks_for(controller: str, horizon: float = HORIZON, **overrides):
    sc = get_scenario("thesis-ch4")
    settings = sc.settings({"engine": "python", **PASSING, **overrides})  # mutations patch the Python kernels
    return {c.name: c for c in run_verification(sc, settings, controller, horizon=horizon)}


def failed(checks) -> set[str]:
    return {name for name, c in checks.items() if not c.passed}


@pytest.mark.parametrize("controller", ["bac", "pac"])
def test_default_laws_pass_every_check(controller):
    checks = checks_for(controller)
    assert failed(checks) == set(), {k: checks[k].detail for k in failed(checks)}
    assert checks[f"lyapunov_proof_{controller}"].value <= 1e-5
    # the update-path run really took the paths it vouches for
    detail = checks["update_paths"].detail
    if controller == "bac":
        assert "steps within 1e-6 of a bound: 0" not in detail
    else:
        assert "bound enforcements (clip): 0" not in detail and "projection acting: 0" not in detail


@pytest.mark.parametrize("controller, broken", [
    ("bac", "-2 sum (delta - delta_hat) r tau"),
    ("pac", "left [delta_min, delta_max]"),
])
def test_printed_signs_fail_the_proof_check_and_name_the_term(capsys, controller, broken):
    code = main(["verify", "thesis-ch4", "--controller", controller, "--horizon", str(HORIZON),
                 "--set", "update_sign=as_printed", "--set", "rho=2.5", "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert code == 1 and obj["passed"] is False
    by_name = {c["name"]: c for c in obj["checks"]}
    proof = by_name[f"lyapunov_proof_{controller}"]
    assert proof["passed"] is False and broken in proof["detail"]
    # the simulation still matches the analysis of the law it runs: only the proof is broken
    assert by_name[f"lyapunov_identity_{controller}"]["passed"] is True
    assert by_name["bounding_function_3_29"]["passed"] is True  # rho is not what fails here


def test_thesis_rho_breaks_the_bounding_premise():
    checks = checks_for("pac", rho=0.35)
    assert checks["lyapunov_proof_pac"].passed and checks["lyapunov_identity_pac"].passed  # the law is fine
    bound = checks["bounding_function_3_29"]
    assert not bound.passed and bound.value > 1.0 and "(3.29) fails" in bound.detail


def test_sac_under_a_deficiency_is_outside_its_proof():
    checks = checks_for("sac")
    assert {"effectiveness_within_proof_bounds", "lyapunov_proof_sac"} <= failed(checks)
    assert "-sum delta r tau" in checks["lyapunov_proof_sac"].detail
    assert checks["lyapunov_identity_sac"].passed
    assert failed(checks_for("sac", delta=0.0)) == set()


ORIGINAL = {name: getattr(K, name) for name in ("desired_compensation_into", "clipped_euler_step_into", "projection_entry")}


def _flip(fn, index=None):
    def mutated(*args):
        out = fn(*args)
        if index is None:
            return -out
        out = list(out)
        out[index] = -out[index]
        return tuple(out)
    return mutated


def _flip_phi_update(*args):
    ORIGINAL["desired_compensation_into"](*args)
    dphi = args[-1]
    dphi[:] = -dphi


def _euler_backwards(x, dx, h, start, lower, upper, out, hits):
    ORIGINAL["clipped_euler_step_into"](x, -dx, h, start, lower, upper, out, hits)


def _flip_projection_layer(theta, y, lower, upper, eps):
    out = ORIGINAL["projection_entry"](theta, y, lower, upper, eps)
    return -out if out != y else out


MUTATIONS = {
    # (kernel, replacement factory, controller, checks that must fail)
    "bac log-odds step sign": ("bac_log_odds_rate", lambda f: _flip(f), "bac", {"update_paths", "lyapunov_identity_bac"}),
    "pac update sign": ("pac_rate_entry", lambda f: _flip(f), "pac", {"update_paths", "lyapunov_identity_pac"}),
    "pac clipped step direction": ("clipped_euler_step_into", lambda f: _euler_backwards, "pac", {"update_paths"}),
    "projection inside its layer": ("projection_entry", lambda f: _flip_projection_layer, "pac", {"update_paths"}),
    "phi_hat update sign": ("desired_compensation_into", lambda f: _flip_phi_update, "bac", {"update_paths", "lyapunov_identity_bac"}),
}


@pytest.mark.parametrize("mutation", sorted(MUTATIONS))
def test_a_mutated_update_path_makes_verify_fail(monkeypatch, mutation):
    name, make, controller, must_fail = MUTATIONS[mutation]
    monkeypatch.setattr(K, name, make(getattr(K, name)))
    if mutation == "projection inside its layer":
        # With the layer flipped the bound repels and the tight continuous runs crawl for minutes, so
        # only the sampled update-path check of verify is run here.
        sc = get_scenario("thesis-ch4")
        check = update_path_check(sc, sc.settings({"engine": "python"}), controller, HORIZON)
        checks = {check.name: check}
    else:
        checks = checks_for(controller)
    assert must_fail <= failed(checks), {k: (c.value, c.detail) for k, c in checks.items() if k in must_fail}


def test_verify_reports_vacuous_projection_check():
    # gamma_delta tiny: PAC's estimate never reaches the boundary layer, so (3.47) is only an identity
    checks = checks_for("pac", gamma_delta=1e-6)
    proof = checks["lyapunov_proof_pac"]
    assert not proof.passed and "vacuous" in proof.detail
    assert np.isfinite(proof.value)


def test_verify_says_what_it_is_doing_step_by_step(caplog):
    """A long verification (an arm of many joints) shows where it is: one line as each step starts and
    one with its time, on the ``adaptarm.verify`` logger (the CLI prints them on stderr)."""
    import logging

    caplog.set_level(logging.INFO, logger="adaptarm.verify")
    checks_for("pac", horizon=0.5)
    lines = [r.getMessage() for r in caplog.records if r.name == "adaptarm.verify"]
    assert lines[0].startswith("verify thesis-ch4 / pac: 2 joints, horizon 0.5 s (Ctrl-C stops it")
    steps = ["model identities", "estimate bounds", "update paths", "Lyapunov analysis (a tight continuous run)",
             "sampled against continuous"]
    assert [line.removeprefix("verify: ").removesuffix(" ...") for line in lines[1::2]] == steps
    assert all(line.startswith(f"verify: {step}: ") and line.endswith(" s") for line, step in zip(lines[2::2], steps,
                                                                                                     strict=True))
