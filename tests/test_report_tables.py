"""Report tables: Table 4.1 and Tables 5.1-5.5 with the perfect-tracking rows, the abstract's metric."""

import re

import numpy as np
import pytest
from rich.console import Console

from adaptarm.analysis.metrics import mean_summed_ise
from adaptarm.analysis.perfect_tracking import perfect_tracking_integrals
from adaptarm.errors import ParameterError
from adaptarm.reports import ch4, ch5
from adaptarm.scenarios import CASES, get_scenario

SHORT_CH4 = {"t_final": 0.5, "engine": "python"}
SHORT_CH5 = {"t_final": 0.2, "engine": "python"}


def _perfect(name, overrides, t_final):
    scenario = get_scenario(name)
    setup = scenario.build(scenario.settings(overrides), "pac")
    return perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, t_final)


@pytest.fixture(scope="module")
def ch4_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ch4")
    outcomes = {f"default-{c}": ch4.run_or_load(root, f"default-{c}", "thesis-ch4", c, dict(SHORT_CH4), False)
                for c in ch4.CONTROLLERS}
    return outcomes, {c: outcomes[f"default-{c}"].result for c in ch4.CONTROLLERS}


@pytest.fixture(scope="module")
def ch5_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ch5")
    return ch5.run_campaign(root, overrides=dict(SHORT_CH5), resume=False, sensitivity=False,
                            console=Console(quiet=True))


def test_thesis_abstract_is_the_mean_summed_error_integral():
    """2.816 (BAC) and 1.012 (PAC) are the mean over the five cases of int e1^2 + int e2^2 of Tables 5.1-5.5."""
    thesis = ch5.thesis_abstract_errors()
    # the tables give 2.8167 and 1.0117 to their four printed decimals
    assert thesis["bac"] == pytest.approx(2.8167, abs=5e-5)
    assert thesis["pac"] == pytest.approx(1.0117, abs=5e-5)
    # the abstract's figures agree to within one unit of their last printed digit (2.8167 -> 2.816)
    for c, printed in ch5.THESIS_ABSTRACT_AVERAGE_ERROR.items():
        assert thesis[c] == pytest.approx(printed, abs=1e-3)


def test_mean_summed_ise():
    values = np.array([[0.1, 0.2], [0.3, 0.5], [0.0, 1.0]])
    assert mean_summed_ise(values) == pytest.approx(np.mean(values.sum(axis=1)), rel=1e-15)
    with pytest.raises(ParameterError, match="ise_per_case"):
        mean_summed_ise([0.1, 0.2])


def test_table_4_1_has_perfect_tracking_rows_and_no_rms(ch4_runs):
    _, results = ch4_runs
    duration = results["pac"].metrics.duration
    perfect = _perfect("thesis-ch4", SHORT_CH4, duration)
    table = ch4._table_4_1(results, perfect).set_index("metric")
    assert not any("RMS" in name for name in table.index)
    for c in ch4.CONTROLLERS:
        m = results[c].metrics
        # ours: the commanded-torque integrals of the run, exactly as the metrics give them
        assert table.loc[ch4.TABLE_4_1_ROWS[2], f"{c.upper()} ours"] == m.ist[0]
        assert table.loc[ch4.TABLE_4_1_ROWS[0], f"{c.upper()} thesis"] == ch4.THESIS_TABLE_4_1[c][0]
        for j in range(2):
            for kind in ("applied", "commanded"):
                row = f"perfect tracking: int tau{j + 1}^2 dt, {kind} (joint {j + 1})"
                assert table.loc[row, f"{c.upper()} ours"] == pytest.approx(getattr(perfect, kind)[j], rel=1e-12)
                assert np.isnan(table.loc[row, f"{c.upper()} thesis"])


def test_chapter_4_markdown_computes_the_factor(ch4_runs):
    outcomes, results = ch4_runs
    md = ch4._markdown(results, outcomes, [], False, 0.0, dict(SHORT_CH4))
    assert "RMS tau" not in md and "| perfect tracking: int tau1^2 dt, commanded (joint 1)" in md
    duration = results["pac"].metrics.duration
    perfect = _perfect("thesis-ch4", SHORT_CH4, duration)
    factors = [perfect.commanded[j] / ch4.THESIS_TABLE_4_1[c][2 + j] for c in ch4.CONTROLLERS for j in range(2)]
    # the paragraph quotes the computed range of factors, rounded to whole numbers
    assert f"are {min(factors):.0f} to {max(factors):.0f} times smaller" in md


def test_chapter_5_tables_and_summary(ch5_runs, tmp_path):
    outcomes = ch5_runs
    summary = ch5.campaign_summary(outcomes, "motor")
    abstract = summary["abstract_error_rad2s"]
    for c in ch5.CONTROLLERS:
        ise = [outcomes[f"{case}-{c}"].result.metrics.ise for case in CASES]
        assert abstract["ours"][c] == pytest.approx(np.mean(np.sum(ise, axis=1)), rel=1e-12)
        assert abstract["thesis_tables"][c] == pytest.approx(ch5.thesis_abstract_errors()[c], rel=1e-15)
        assert summary["average_error_deg"][c] == pytest.approx(
            np.mean([outcomes[f"{case}-{c}"].result.metrics.average_error_deg for case in CASES]), rel=1e-12)
    assert abstract["thesis_abstract"] == {"bac": 2.816, "pac": 1.012}
    case = "deficiency60"
    duration = outcomes[f"{case}-pac"].result.metrics.duration
    perfect = _perfect(f"qarm-{case}", SHORT_CH5, duration)
    entry = next(e for e in summary["cases"] if e["case"] == case and e["controller"] == "sac")
    np.testing.assert_allclose(entry["perfect_tracking"]["commanded"], perfect.commanded, rtol=1e-12)
    table = ch5._case_table(case, outcomes).set_index("metric")
    for j, joint in enumerate(("shoulder", "elbow")):
        row = f"perfect tracking: int tau{j + 1}^2 dt, applied ({joint})"
        assert table.loc[row, "BAC ours"] == pytest.approx(perfect.applied[j], rel=1e-12)
    md = ch5.campaign_markdown(outcomes, tmp_path, "motor", 0.0, figures=False)
    assert "## The abstract's average error" in md and "time-averaged error norm, ours [deg]" in md
    assert re.search(r"\|\s+2\.8167\s+\|", md)  # the thesis's tables' figure, to their four decimals


def test_every_sensitivity_variant_of_both_chapters_is_valid_settings():
    """A variant the settings refuse would stop ``make demo`` midway: each is checked here, cheaply."""
    from adaptarm.scenarios import get_scenario

    for _, variant, controllers in ch4.SENSITIVITY:
        settings = get_scenario("thesis-ch4").settings({"record_every": ch4.TRACE_EVERY, **variant})
        for c in controllers:
            get_scenario("thesis-ch4").build(settings, c)
    for _, variant in ch5.SENSITIVITY:
        scenario = get_scenario(f"qarm-{ch5.SENSITIVITY_CASE}")
        settings = scenario.settings({"fidelity": "motor", "record_every": ch5.TRACE_EVERY, **variant})
        for c in ("bac", "pac"):
            scenario.build(settings, c)
