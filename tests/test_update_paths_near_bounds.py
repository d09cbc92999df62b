"""``update_paths`` on an arm whose sampled loop diverges before a raised gain takes the bound paths
(issue 21: ``verify urdf:planar3.urdf --controller pac`` failed it although every step was right)."""

from pathlib import Path

import adaptarm
from adaptarm.scenarios import get_scenario
from adaptarm.verification.checks import NEAR_BOUND, update_path_check

URDF = Path(adaptarm.__file__).parent / "models" / "urdf" / "planar3.urdf"


def test_a_diverging_raised_gain_falls_back_to_a_start_next_to_a_bound():
    scenario = get_scenario(f"urdf:{URDF}")
    check = update_path_check(scenario, scenario.settings({}), "pac", 5.0)
    # x1 from the midpoint never reaches a bound, x10 diverges: the paths are taken from next to the upper bound
    assert check.passed and check.value <= 1e-9, check.detail
    assert "gamma_delta x10 diverged" in check.detail and f"{100 * NEAR_BOUND:g} % of its bounds' width inside the upper" \
        in check.detail, check.detail
    assert "projection acting: 0" not in check.detail and "bound enforcements (clip): 0" not in check.detail, check.detail
