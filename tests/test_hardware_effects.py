"""Hardware effects of the QArm plant (issue 9, item 1): each acts as its model says, and off it
changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.plant import DYNAMIXEL_SPEED_UNIT, Sensor


def test_the_dynamixel_speed_unit_is_0_229_rpm_in_rad_per_s():
    assert DYNAMIXEL_SPEED_UNIT == pytest.approx(0.0239808, rel=1e-6)


def test_the_speed_channel_is_rounded_to_whole_units_and_exact_when_off():
    rng = np.random.default_rng(5)
    unit = DYNAMIXEL_SPEED_UNIT
    rounded, exact = Sensor(counts_per_rev=None, speed_unit=unit), Sensor(counts_per_rev=None)
    for _ in range(20):
        q, dq = rng.normal(size=2), rng.normal(scale=0.5, size=2)
        q_m, dq_m, _ = rounded.measure(rounded.init(q), q, dq, 0.002)
        counts = dq_m / unit
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # whole units
        assert np.all(np.abs(dq_m - dq) <= 0.5 * unit + 1e-15)  # the nearest one
        assert np.array_equal(q_m, q)  # the angle is untouched
        q_e, dq_e, _ = exact.measure(exact.init(q), q, dq, 0.002)
        assert np.array_equal(dq_e, dq) and np.array_equal(q_e, q)  # off: bit for bit


def test_a_velocity_below_half_a_unit_reads_zero():
    sensor = Sensor(counts_per_rev=None, speed_unit=DYNAMIXEL_SPEED_UNIT)
    dq = np.array([0.49, -0.49, 0.51]) * DYNAMIXEL_SPEED_UNIT
    _, dq_m, _ = sensor.measure(sensor.init(np.zeros(3)), np.zeros(3), dq, 0.002)
    np.testing.assert_allclose(dq_m, [0.0, 0.0, DYNAMIXEL_SPEED_UNIT], atol=1e-15)


@pytest.mark.parametrize(("kwargs", "named"), [({"speed_unit": -0.1}, "speed_unit"), ({"speed_unit": 0.0}, "speed_unit"),
                                               ({"speed_unit": float("nan")}, "speed_unit"),
                                               ({"speed_unit": 0.02, "velocity": "difference"}, "speed_unit")])
def test_a_bad_speed_unit_is_refused_naming_it(kwargs, named):
    with pytest.raises(ParameterError, match=named):
        Sensor(**kwargs)


def test_the_qarm_speed_quantisation_acts_at_the_motor_level_and_off_changes_nothing():
    sc = get_scenario("qarm-deficiency60")
    base = sc.run(sc.settings({"t_final": 2.0}), "pac")
    assert base.meta["sensor"] is None  # motor level: exact sensing
    rounded = sc.run(sc.settings({"t_final": 2.0, "speed_unit_rpm": 0.229}), "pac")
    sensor = rounded.meta["sensor"]
    assert sensor["speed_unit"] == pytest.approx(DYNAMIXEL_SPEED_UNIT) and sensor["counts_per_rev"] is None
    assert not np.array_equal(rounded.q, base.q)  # it acts
    again = sc.run(sc.settings({"t_final": 2.0}), "pac")
    assert np.array_equal(again.q, base.q) and np.array_equal(again.tau, base.tau)


def test_the_differenced_velocity_acts_at_the_motor_level_with_its_cutoff():
    sc = get_scenario("qarm-deficiency60")
    res = sc.run(sc.settings({"t_final": 1.0, "velocity": "difference", "velocity_cutoff_hz": 20.0}), "bac")
    assert res.meta["sensor"]["velocity"] == "difference" and res.meta["sensor"]["cutoff_hz"] == 20.0
    sensing = sc.run(sc.settings({"t_final": 1.0, "fidelity": "sensing", "speed_unit_rpm": 0.229}), "bac")
    assert sensing.meta["sensor"]["counts_per_rev"] == 4096  # from the sensing level on, the encoder too


@pytest.mark.parametrize(("setting", "named"), [
    (["speed_unit_rpm=-1"], "speed_unit_rpm"), (["speed_unit_rpm=nan"], "speed_unit_rpm"),
    (["velocity=difference", "speed_unit_rpm=0.229"], "speed_unit_rpm"),
    (["velocity_cutoff_hz=20"], "velocity_cutoff_hz"), (["velocity=difference", "velocity_cutoff_hz=0"], "velocity_cutoff_hz"),
])
def test_bad_sensing_settings_exit_2_naming_them(capsys, setting, named):
    argv = ["run", "qarm-deficiency60"]
    for item in setting:
        argv += ["--set", item]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err
