"""Decimated recording: the loop's tallies and running sums against the trace, and against a full run."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from adaptarm.analysis.metrics import compute_metrics
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.binding import recorded_samples
from adaptarm.simulation.result import SimulationResult


def _run(scenario: str, controller: str, **overrides):
    sc = get_scenario(scenario)
    return sc.run(sc.settings(overrides), controller)


@pytest.fixture(scope="module")
def pac_full():
    return _run("thesis-ch4", "pac", t_final=2.0, delta_hat0=-0.76)


@pytest.fixture(scope="module")
def pac_every7():
    return _run("thesis-ch4", "pac", t_final=2.0, delta_hat0=-0.76, record_every=7)


def _assert_metrics_equal(a, b, rtol):
    for key, value in a.to_dict().items():
        np.testing.assert_allclose(value, b.to_dict()[key], rtol=rtol, atol=1e-15, err_msg=key)


def test_loop_totals_equal_the_metrics_of_the_full_trace(pac_full):
    assert pac_full.totals is not None
    _assert_metrics_equal(pac_full.metrics, compute_metrics(pac_full), rtol=1e-12)
    assert sum(pac_full.bound_enforcements) > 0  # the start next to the bound makes the check bite
    assert pac_full.bound_enforcements == [int(v) for v in pac_full.bound_hits.sum(axis=0)]


def test_stage_fractions_from_the_loop_equal_the_flags_of_the_full_trace():
    res = _run("qarm-deficiency80", "pac", t_final=3.0, pwm_limit=0.05)
    assert res.totals is not None and max(res.stage_fraction("saturation")) > 0.05
    for stage in ("saturation", "rate_limit", "joint_limit"):
        np.testing.assert_allclose(res.stage_fraction(stage), res.stage_flags[stage].mean(axis=0), rtol=1e-12)


def test_a_decimated_run_keeps_every_kth_sample_and_the_exact_metrics(pac_full, pac_every7):
    ks = recorded_samples(2000, 7)
    assert ks[-1] == 2000 and ks[1] == 7 and pac_every7.t.shape == ks.shape
    np.testing.assert_allclose(pac_every7.t, pac_full.t[ks], rtol=0, atol=1e-12)
    for name in ("q", "dq", "tau", "tau_applied", "phi_hat", "delta_hat", "bound_hits"):
        np.testing.assert_allclose(getattr(pac_every7, name), getattr(pac_full, name)[ks], rtol=1e-12, atol=1e-14,
                                   err_msg=name)
    _assert_metrics_equal(pac_every7.metrics, pac_full.metrics, rtol=1e-12)
    assert pac_every7.bound_enforcements == pac_full.bound_enforcements
    # the decimated trace alone would get them wrong: the tallies are what keeps them exact
    assert abs(compute_metrics(pac_every7).ist[0] / pac_full.metrics.ist[0] - 1) > 1e-6


def test_truncating_a_decimated_run_is_exact_at_its_recorded_samples(pac_full, pac_every7):
    t_end = float(pac_every7.t[100])  # a recorded sample
    _assert_metrics_equal(pac_every7.truncate(t_end).metrics, pac_full.truncate(t_end).metrics, rtol=1e-12)
    _assert_metrics_equal(pac_full.truncate(t_end).metrics, compute_metrics(pac_full.truncate(t_end)), rtol=1e-10)


def test_save_and_load_keep_the_totals_and_the_trace_checksum(tmp_path, pac_every7):
    pac_every7.save(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["trace_sha256"] == hashlib.sha256((tmp_path / "trace.parquet").read_bytes()).hexdigest()
    back = SimulationResult.load(tmp_path)
    _assert_metrics_equal(back.metrics, pac_every7.metrics, rtol=0)
    assert back.bound_enforcements == pac_every7.bound_enforcements
    t_end = float(pac_every7.t[50])
    _assert_metrics_equal(back.truncate(t_end).metrics, pac_every7.truncate(t_end).metrics, rtol=0)


def test_engines_agree_on_a_decimated_run(pac_every7):
    python = _run("thesis-ch4", "pac", t_final=2.0, delta_hat0=-0.76, record_every=7, engine="python")
    assert pac_every7.meta["engine"] == "compiled" or pytest.importorskip("numba") is None
    np.testing.assert_allclose(python.q, pac_every7.q, rtol=1e-10, atol=1e-12)
    _assert_metrics_equal(python.metrics, pac_every7.metrics, rtol=1e-10)


def test_a_diverging_state_entry_is_named():
    from adaptarm.errors import SimulationDiverged

    with pytest.raises(SimulationDiverged, match=r"delta_hat\d|phi_hat_\w+"):
        _run("thesis-ch4", "pac", t_final=5.0, update_sign="as_printed", mode="continuous", state_bound=50.0,
             engine="auto")


def test_continuous_integrals_do_not_depend_on_the_recording_interval():
    fine = _run("thesis-ch4", "pac", t_final=3.0, mode="continuous")
    coarse = _run("thesis-ch4", "pac", t_final=3.0, mode="continuous", record_dt=0.05)
    assert coarse.t.shape[0] == 61 and fine.t.shape[0] == 3001
    for name in ("ise", "ist", "ist_applied", "average_error_deg", "rms_norm_error_deg"):
        np.testing.assert_allclose(getattr(coarse.metrics, name), getattr(fine.metrics, name), rtol=1e-5, err_msg=name)
    # and the ODE's own integrals equal the trapezoid over the fine trace (3001 samples)
    np.testing.assert_allclose(fine.metrics.ise, compute_metrics(fine).ise, rtol=1e-5)
    np.testing.assert_allclose(fine.metrics.ist, compute_metrics(fine).ist, rtol=1e-5)
    # the coarse trace alone would not give them
    assert abs(compute_metrics(coarse).ist[0] / fine.metrics.ist[0] - 1) > 1e-4
    t_end = 1.5
    np.testing.assert_allclose(coarse.truncate(t_end).metrics.ise, fine.truncate(t_end).metrics.ise, rtol=1e-5)


def test_truncating_a_decimated_run_keeps_exact_counts_and_fractions(pac_full, pac_every7):
    limited = dict(t_final=3.0, fidelity="limits", q0_deg=[84.9, 74.9])  # starts at the stops, saturates
    full = _run("qarm-overdrive40", "pac", **limited)
    dec = _run("qarm-overdrive40", "pac", record_every=7, **limited)
    assert max(full.stage_fraction("joint_limit")) > 0 and sum(full.bound_enforcements) > 0
    for t_end in (float(dec.t[-1]), float(dec.t[120]), float(dec.t[33])):
        a, b = dec.truncate(t_end), full.truncate(t_end)
        assert a.bound_enforcements == b.bound_enforcements
        for stage in ("saturation", "rate_limit", "joint_limit"):
            np.testing.assert_allclose(a.stage_fraction(stage), b.stage_fraction(stage), rtol=1e-12, err_msg=stage)
        _assert_metrics_equal(a.metrics, b.metrics, rtol=1e-12)
    assert dec.truncate(float(dec.t[-1])).bound_enforcements == full.bound_enforcements
    for t_end in (1.0, 2.5):  # the full run's truncation equals its own trace's counts
        b = pac_full.truncate(t_end)
        assert b.bound_enforcements == [int(v) for v in b.bound_hits.sum(axis=0)]
