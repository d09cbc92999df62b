"""Actuator chain stages, each on its own, and the plant layers (sensing, joint limits)."""

import numpy as np
import pytest

from adaptarm.actuators import (
    ConstantEffectiveness,
    LinearTorqueToPWM,
    Motor,
    PolynomialTorqueToPWM,
    PWMActuation,
    RateLimiter,
    Saturation,
    TableTorqueToPWM,
)
from adaptarm.actuators.chain import BACK_EMF, KT, RESISTANCE
from adaptarm.errors import ParameterError
from adaptarm.simulation.plant import JointLimits, Sensor


def test_saturation_clips_exactly_at_its_bound():
    sat = Saturation(limit=0.4)
    u = np.array([-1.0, -0.4, 0.39, 0.4000001, 2.0])
    out, flags = sat.apply(u)
    np.testing.assert_array_equal(out, [-0.4, -0.4, 0.39, 0.4, 0.4])
    np.testing.assert_array_equal(flags, [1, 0, 0, 1, 1])
    off, flags = Saturation(limit=0.4, enabled=False).apply(u)
    np.testing.assert_array_equal(off, u) and np.testing.assert_array_equal(flags, 0)
    with pytest.raises(ParameterError, match="limit: must be in"):
        Saturation(limit=1.5)


def test_rate_limiter_matches_hand_computed_sequence():
    rl = RateLimiter(rate=0.5, initial=0.1)
    h = 0.1  # at most 0.05 per sample
    inputs = [0.3, 0.3, 0.0, 0.0, 0.21, -1.0]
    expected = [0.15, 0.20, 0.15, 0.10, 0.15, 0.10]  # Simulink semantics: the limit acts on the previous output
    y = rl.init(1)
    outs = []
    for u in inputs:
        y, _ = rl.apply(y, np.array([u]), h)
        outs.append(float(y[0]))
    np.testing.assert_allclose(outs, expected, atol=1e-15)


def test_rate_limiter_slope_never_exceeds_limit(rng):
    rl = RateLimiter(rate=0.5)
    h = 0.002
    y = rl.init(2)
    prev = y.copy()
    for _ in range(2000):
        y, flags = rl.apply(y, rng.uniform(-1, 1, 2), h)
        assert np.all(np.abs(y - prev) <= 0.5 * h + 1e-15)
        prev = y.copy()


def test_linear_law_inverts_the_motor_at_zero_speed(rng):
    conv = LinearTorqueToPWM(servos=[2.0, 1.0])
    motor = Motor(servos=(2.0, 1.0))
    for _ in range(50):
        tau = rng.uniform(-8, 8, 2)
        np.testing.assert_allclose(motor.torque(conv.duty(tau), np.zeros(2)), tau, rtol=1e-14)
    # and back-EMF opposes motion: Kt Ke / R per servo
    damping = motor.torque(np.zeros(2), np.array([1.0, 1.0]))
    np.testing.assert_allclose(damping, -np.array([2.0, 1.0]) * KT * BACK_EMF / RESISTANCE)
    assert abs(KT * BACK_EMF / RESISTANCE - 3.37) < 0.01  # qarm.md: about 3.37 N m s/rad per servo


def test_polynomial_and_table_laws():
    poly = PolynomialTorqueToPWM([0.0, 1.0 / KT], servos=[1.0, 1.0])  # linear current: same as (2.10)
    lin = LinearTorqueToPWM(servos=[1.0, 1.0])
    tau = np.array([-3.0, 2.5])
    np.testing.assert_allclose(poly.duty(tau), lin.duty(tau), rtol=1e-14)
    table = TableTorqueToPWM(torque=[0.0, 1.0, 3.0], duty=[0.0, 0.1, 0.2])
    np.testing.assert_allclose(table.duty(np.array([-2.0, 0.5, 10.0])), [-0.15, 0.05, 0.2])
    with pytest.raises(ParameterError, match="torque"):
        TableTorqueToPWM(torque=[1.0, 0.5], duty=[0.0, 0.1])


def test_pwm_actuation_order_and_flags():
    act = PWMActuation(ConstantEffectiveness([-0.5, 0.0]), LinearTorqueToPWM(servos=[2.0, 1.0]),
                       Saturation(0.4), RateLimiter(0.5), Motor(servos=(2.0, 1.0)))
    state = act.init()
    held, state, flags = act.sample(state, 0.0, np.array([100.0, 0.001]), 0.002)
    # Lambda first (0.5 x 100), then conversion, then saturation at 0.4, then the rate limit (0.001 per sample)
    np.testing.assert_allclose(held, [0.001, LinearTorqueToPWM(servos=[2.0, 1.0]).duty(np.array([0.0, 0.001]))[1]])
    np.testing.assert_array_equal(flags, [[1, 0], [1, 0]])
    assert act.stage_names == ("saturation", "rate_limit")


def test_sensor_quantisation_and_difference_velocity():
    sensor = Sensor(counts_per_rev=4096)
    step = 2 * np.pi / 4096
    q = np.array([0.3 * step, 1.6 * step])
    np.testing.assert_allclose(sensor.quantise(q), [0.0, 2 * step])
    diff = Sensor(counts_per_rev=None, velocity="difference", cutoff_hz=1e6)  # no filtering to speak of
    state = diff.init(np.zeros(1))
    _, v, state = diff.measure(state, np.array([0.01]), np.array([99.0]), 0.01)
    assert v[0] == pytest.approx(1.0, rel=1e-6)
    with pytest.raises(ParameterError, match="velocity"):
        Sensor(velocity="tachometer")


def test_joint_limits_stop_the_arm():
    lim = JointLimits([-1.0, -1.0], [1.0, 1.0])
    z, on = lim.apply(np.array([1.2, 0.0, 3.0, -2.0]))
    np.testing.assert_array_equal(z, [1.0, 0.0, 0.0, -2.0])
    np.testing.assert_array_equal(on, [1, 0])
    z, on = lim.apply(np.array([1.0, 0.0, -3.0, 0.0]))  # moving back inside is allowed
    np.testing.assert_array_equal(z, [1.0, 0.0, -3.0, 0.0])
    with pytest.raises(ParameterError, match="lower: must be < upper"):
        JointLimits([1.0], [0.0])
