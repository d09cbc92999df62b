"""Hardware effects of the QArm plant (issue 9, item 1): each acts as its model says, and off it
changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.plant import DYNAMIXEL_SPEED_UNIT, Sensor


def _refused(capsys, setting: list[str], named: str, *, short: bool = False) -> None:
    """``adaptarm run qarm-deficiency60 --set ...`` exits 2 naming ``named``, without a traceback."""
    argv = ["run", "qarm-deficiency60", *(["--set", "t_final=0.1"] if short else [])]
    for item in setting:
        argv += ["--set", item]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err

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
    _refused(capsys, setting, named)


# -- stick-slip (Stribeck) friction ---------------------------------------------------------------

from adaptarm.actuators.chain import (  # noqa: E402
    COPPER_TEMPERATURE_COEFFICIENT,
    MAGNET_TEMPERATURE_COEFFICIENT,
    XM540_CURRENT_LIMIT,
    Motor,
)
from adaptarm.models.qarm import FRICTION_COULOMB, FRICTION_VISCOUS, qarm_shoulder_elbow, stribeck_friction  # noqa: E402


def test_the_stribeck_peak_is_the_breakaway_torque_at_the_breakaway_velocity():
    bv, bc, bs = np.array([0.05, 0.0]), np.array([0.67, 0.6]), np.array([0.3, 0.2])
    w_brk = 0.08
    w = np.linspace(1e-4, 1.0, 100001)
    f = np.array([stribeck_friction(bv, bc, 1e-4, bs, w_brk, np.array([x, x])) for x in w[::10]])
    peak = np.argmax(f, axis=0)
    for j in range(2):
        assert w[::10][peak[j]] == pytest.approx(w_brk, rel=0.05)  # the peak sits at the breakaway velocity
        assert f[peak[j], j] == pytest.approx(bc[j] + bs[j] + bv[j] * w_brk, rel=1e-3)  # and is the breakaway torque
    fast = stribeck_friction(bv, bc, 1e-4, bs, w_brk, np.array([1.0, -1.0]))
    np.testing.assert_allclose(fast, [bc[0] + bv[0], -bc[1]], rtol=1e-9)  # far above it: Coulomb + viscous again


def test_without_a_stribeck_peak_the_friction_is_the_two_parameter_law_bit_for_bit():
    rng = np.random.default_rng(2)
    bv, bc = np.array(FRICTION_VISCOUS[1:3]), np.array(FRICTION_COULOMB[1:3])
    for width in (0.0, 0.01):
        for dq in rng.normal(scale=0.3, size=(20, 2)):
            ref = bv * dq + bc * (np.tanh(dq / width) if width else np.sign(dq))
            assert np.array_equal(stribeck_friction(bv, bc, width, np.zeros(2), 0.1, dq), ref)
    plain, with_zero = qarm_shoulder_elbow(friction_width=0.01), qarm_shoulder_elbow(friction_width=0.01, bs2=0.0, bs3=0.0)
    assert np.array_equal(plain.theta, with_zero.theta)


def test_a_torque_between_coulomb_and_breakaway_sticks_and_one_above_slides():
    """A joint pushed by a torque above its Coulomb level but below breakaway creeps below the breakaway
    velocity (stuck); without the peak, the same torque accelerates it (J w' = tau - f(w), 2 s)."""
    from scipy.integrate import solve_ivp

    bv, bc, bs, w_brk, width = np.array([0.0457]), np.array([0.6701]), np.array([0.3]), 0.1, 0.01

    def final_speed(tau: float, peak: np.ndarray) -> float:
        sol = solve_ivp(lambda t, w: (tau - stribeck_friction(bv, bc, width, peak, w_brk, w)) / 0.2, (0.0, 2.0), [0.0],
                        rtol=1e-9, atol=1e-12, method="LSODA")
        return float(sol.y[0, -1])

    assert final_speed(0.85, bs) < w_brk  # stuck: 0.85 N m is below the 0.97 N m breakaway
    assert final_speed(0.85, np.zeros(1)) > 1.0  # no peak: it slides (10 x w_brk, towards 3.9 rad/s)
    assert final_speed(1.1, bs) > 1.0  # above breakaway it breaks away


def test_the_qarm_breakaway_setting_acts_and_at_the_coulomb_level_changes_nothing():
    sc = get_scenario("qarm-deficiency60")
    base = sc.run(sc.settings({"t_final": 2.0}), "pac")
    same = sc.run(sc.settings({"t_final": 2.0, "breakaway_torque": list(FRICTION_COULOMB[1:3])}), "pac")
    assert np.array_equal(same.q, base.q) and np.array_equal(same.tau, base.tau)  # a zero peak: bit for bit
    stuck = sc.run(sc.settings({"t_final": 2.0, "breakaway_torque": [1.0, 0.9], "breakaway_velocity": 0.05}), "pac")
    assert not np.array_equal(stuck.q, base.q)
    setup = sc.build(sc.settings({"breakaway_torque": [1.0, 0.9]}), "pac")
    model = setup.model
    np.testing.assert_allclose([model.theta_dict()["bs2"], model.theta_dict()["bs3"]],
                               [1.0 - FRICTION_COULOMB[1], 0.9 - FRICTION_COULOMB[2]], rtol=1e-12)
    assert model.theta_dict()["breakaway_velocity"] == 0.1


# -- current limit and thermal derating -----------------------------------------------------------


def test_the_current_limit_caps_the_torque_and_off_changes_nothing():
    free, capped = Motor(servos=(2.0, 1.0)), Motor(servos=(2.0, 1.0), current_limit=1.0)
    duty, dq = np.array([0.4, -0.4]), np.array([-1.0, 1.0])  # braking against the back-EMF: above 1 A
    np.testing.assert_allclose(capped.torque(duty, dq), [2.0 * free.kt, -free.kt], rtol=1e-12)
    assert np.all(np.abs(free.current(duty, dq)) > 1.0)
    small = np.array([0.05, -0.02])
    assert np.array_equal(capped.torque(small, np.zeros(2)), free.torque(small, np.zeros(2)))  # below the cap: exact
    i_ref = (duty * free.supply - free.ke * dq) / free.resistance  # off: the motor law bit for bit
    assert np.array_equal(free.torque(duty, dq), np.array([2.0, 1.0]) * free.kt * i_ref)
    assert XM540_CURRENT_LIMIT == pytest.approx(5.50643, rel=1e-5)


def test_a_hot_winding_derates_the_servo_and_at_25_degrees_changes_nothing():
    cold, rated, hot = Motor(servos=(1.0,)), Motor(servos=(1.0,), temperature=25.0), Motor(servos=(1.0,), temperature=75.0)
    duty, dq = np.array([0.3]), np.array([0.4])
    assert np.array_equal(rated.torque(duty, dq), cold.torque(duty, dq))
    stall = hot.torque(duty, np.zeros(1)) / cold.torque(duty, np.zeros(1))
    expected = (1 + 50 * MAGNET_TEMPERATURE_COEFFICIENT) / (1 + 50 * COPPER_TEMPERATURE_COEFFICIENT)
    assert stall[0] == pytest.approx(expected, rel=1e-12) and expected == pytest.approx(0.7856, abs=1e-4)
    assert hot.effective_ke == pytest.approx(cold.ke * (1 + 50 * MAGNET_TEMPERATURE_COEFFICIENT), rel=1e-12)


@pytest.mark.parametrize("kwargs", [{"current_limit": 0.0}, {"current_limit": -1.0}, {"current_limit": float("inf")},
                                    {"temperature": 200.0}, {"temperature": float("nan")}, {"temperature": "hot"},
                                    {"temperature": True}])
def test_bad_motor_effects_are_refused_naming_them(kwargs):
    with pytest.raises(ParameterError, match=next(iter(kwargs))):
        Motor(servos=(1.0,), **kwargs)


def test_the_qarm_servo_effects_act_on_both_engines_alike():
    sc = get_scenario("qarm-deficiency60")
    over = {"t_final": 1.0, "current_limit_a": 0.5, "winding_temperature_c": 70.0,
            "breakaway_torque": [0.9, 0.8], "friction_width": 0.002}
    res = {e: sc.run(sc.settings({**over, "engine": e}), "bac") for e in ("python", "compiled")}
    assert res["compiled"].meta["engine"] == "compiled"
    np.testing.assert_allclose(res["compiled"].q, res["python"].q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res["compiled"].tau_applied, res["python"].tau_applied, rtol=0, atol=1e-8)
    base = sc.run(sc.settings({"t_final": 1.0, "friction_width": 0.002}), "bac")
    assert np.max(np.abs(res["compiled"].tau_applied)) < np.max(np.abs(base.tau_applied))  # 0.5 A caps the torque
    motor = res["compiled"].meta["actuation"]["motor"]
    assert motor["current_limit"] == 0.5 and motor["temperature"] == 70.0


@pytest.mark.parametrize(("setting", "named"), [
    (["breakaway_torque=[0.5,0.7]"], "breakaway_torque"),  # below the shoulder's Coulomb level
    (["fidelity=ideal", "breakaway_torque=[1,1]"], "breakaway_torque"),
    (["breakaway_velocity=0.05"], "breakaway_velocity"),
    (["breakaway_torque=[1,1]", "breakaway_velocity=0"], "breakaway_velocity"),
    (["fidelity=friction", "current_limit_a=2"], "current_limit_a"), (["current_limit_a=-1"], "current_limit_a"),
    (["winding_temperature_c=400"], "winding_temperature_c"),
    (["fidelity=ideal", "winding_temperature_c=60"], "winding_temperature_c"),
])
def test_bad_plant_and_servo_settings_exit_2_naming_them(capsys, setting, named):
    _refused(capsys, setting, named)


# -- gear backlash: the rotor behind a dead zone ---------------------------------------------------

from adaptarm.actuators.chain import (  # noqa: E402
    XM540_BACKLASH_DEG,
    BacklashPWMActuation,
    LinearTorqueToPWM,
)
from adaptarm.actuators.effectiveness import ConstantEffectiveness  # noqa: E402


def _gear(backlash_deg: float = XM540_BACKLASH_DEG) -> BacklashPWMActuation:
    return BacklashPWMActuation(effectiveness=ConstantEffectiveness([0.0, 0.0]),
                                conversion=LinearTorqueToPWM(servos=[2.0, 1.0]), motor=Motor(servos=(2.0, 1.0)),
                                backlash=np.radians([backlash_deg, backlash_deg]), rotor_inertia=[0.56, 0.14])


def test_inside_the_gap_the_link_gets_no_torque_and_outside_it_the_gear_pushes():
    act = _gear()
    half = 0.5 * np.radians(XM540_BACKLASH_DEG)
    q, dq = np.zeros(2), np.zeros(2)
    for gap in (-0.99 * half, 0.0, 0.99 * half):
        torque, dw = act.drive(0.0, np.array([0.3, -0.3]), q, dq, np.array([gap, gap, 0.0, 0.0]))
        assert np.array_equal(torque, np.zeros(2))  # the dead zone: whatever the duty
        assert np.all(dw[2:] != 0)  # the rotor alone feels the motor
    eps = 1e-4
    torque, _ = act.drive(0.0, np.zeros(2), q, dq, np.array([half + eps, -half - eps, 0.0, 0.0]))
    np.testing.assert_allclose(torque, [5000.0 * eps, -5000.0 * eps], rtol=1e-9)
    pulling, _ = act.drive(0.0, np.zeros(2), q, dq, np.array([half + eps, half + eps, -1.0, -1.0]))
    assert np.array_equal(pulling, np.zeros(2))  # a contact pushes, never pulls


def test_a_reversing_rotor_crosses_the_whole_backlash_before_the_link_feels_it():
    """From contact on one side, a reversed duty drives the rotor across the gap: the link's torque stays
    zero until the rotor has turned by the backlash (0.25 deg) relative to the blocked link."""
    act = _gear()
    half = 0.5 * np.radians(XM540_BACKLASH_DEG)
    w = np.array([half, half, 0.0, 0.0])  # at the positive contact, at rest
    q, dq, held, h = np.zeros(2), np.zeros(2), np.array([-0.05, -0.05]), 1e-5
    travel = np.full(2, np.nan)
    for _ in range(200_000):
        torque, dw = act.drive(0.0, held, q, dq, w)
        first = (torque < 0) & np.isnan(travel)
        travel[first] = w[:2][first] - half  # where each joint's gear first pushes back
        if not np.any(np.isnan(travel)):
            break
        w = w + h * dw
    np.testing.assert_allclose(-travel, np.radians(XM540_BACKLASH_DEG), rtol=1e-3)


@pytest.mark.slow
def test_with_no_gap_and_a_stiff_gear_the_two_mass_arm_is_the_rigid_one():
    sc = get_scenario("qarm-deficiency60")
    rigid = sc.run(sc.settings({"t_final": 3.0}), "bac")
    geared = sc.run(sc.settings({"t_final": 3.0, "backlash_deg": [0.0, 0.0], "gear_stiffness": 20000.0,
                                 "gear_damping": 20.0, "substeps": 4}), "bac")
    np.testing.assert_allclose(geared.metrics.ise, rigid.metrics.ise, rtol=0.02)
    np.testing.assert_allclose(geared.q, rigid.q, rtol=0, atol=np.radians(0.02))


def test_backlash_acts_on_both_engines_alike_and_unset_changes_nothing():
    sc = get_scenario("qarm-deficiency60")
    over = {"t_final": 0.5, "backlash_deg": [0.25, 0.25]}
    res = {e: sc.run(sc.settings({**over, "engine": e}), "pac") for e in ("python", "compiled")}
    assert res["compiled"].meta["engine"] == "compiled" and res["compiled"].meta["actuation"]["kind"] == "pwm-backlash"
    np.testing.assert_allclose(res["compiled"].q, res["python"].q, rtol=0, atol=1e-12)
    base = sc.run(sc.settings({"t_final": 0.5}), "pac")
    assert not np.array_equal(res["compiled"].q, base.q)
    unused = sc.run(sc.settings({"t_final": 0.5, "gear_stiffness": 100.0, "gear_damping": 0.0}), "pac")
    assert np.array_equal(unused.q, base.q) and np.array_equal(unused.tau_applied, base.tau_applied)


def test_a_backlash_arm_runs_on_the_sim_backend(tmp_path):
    cfg = tmp_path / "arm.toml"
    cfg.write_text('scenario = "qarm-deficiency60"\ncontroller = "pac"\nduration = 1.0\nsoft_start = 0.2\n'
                   '[settings]\nbacklash_deg = [0.25, 0.25]\n[supervisor]\njoint_lower_deg = [-85.0, -95.0]\n'
                   'joint_upper_deg = [85.0, 75.0]\npwm_cap = 0.4\n[sim]\npaced = false\n')
    assert main(["hw", "run", str(cfg), "--backend", "sim", "--out", str(tmp_path / "log")]) == 0


@pytest.mark.parametrize(("setting", "named"), [
    (["backlash_deg=[0.25,0.25]", "gear_stiffness=1e7"], "gear_stiffness"),
    (["backlash_deg=[0.25,-1]"], "backlash_deg"), (["backlash_deg=[20,0]"], "backlash_deg"),
    (["fidelity=friction", "backlash_deg=[0.25,0.25]"], "backlash_deg"),
    (["gear_damping=-1"], "gear_damping"),
])
def test_bad_backlash_settings_exit_2_naming_them(capsys, setting, named):
    _refused(capsys, setting, named, short=True)


@pytest.mark.parametrize("setting", [["breakaway_torque=[500,500]"], ["breakaway_torque=[3,3]", "breakaway_velocity=1e-4"],
                                     ["breakaway_torque=[1,1]", "breakaway_velocity=50"]])
def test_a_stribeck_peak_too_steep_to_integrate_is_refused(capsys, setting):
    _refused(capsys, setting, "breakaway", short=True)
