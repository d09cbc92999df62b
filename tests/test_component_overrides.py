"""Overrides are never replaced by a kernel: a method a user replaced (in a subclass, beside a kernel of
their own, or on the instance) keeps the run on the Python engine, which calls it."""

from dataclasses import dataclass

import numpy as np
import pytest

import adaptarm as aa
from adaptarm.actuators.chain import IdealActuation, LinearTorqueToPWM, PolynomialTorqueToPWM, PWMActuation
from adaptarm.errors import ParameterError
from adaptarm.simulation.plant import JointLimits, Sensor

from . import support_overrides as user

ARM = aa.two_link_imi()
GAINS = dict(kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
ZERO = aa.ConstantEffectiveness([0.0, 0.0])


def run(ctrl, act, engine="auto", t_final=0.5, **kw):
    return aa.simulate(ARM, ctrl, aa.thesis_ch4_trajectory(), act, q0=[0.5, 0.5],
                       options=aa.SimulationOptions(t_final=t_final, engine=engine), **kw)


def pd():
    return aa.PD(ARM, kp=400, kd=40)


def test_an_override_beside_an_own_kernel_of_another_method_stays_on_python():
    pytest.importorskip("numba")
    res = run(user.BoxedSAC(ARM, **GAINS), ZERO)
    assert res.meta["engine"] == "python" and "BoxedSAC.advance" in res.meta["engine_reason"]
    assert np.abs(res.phi_hat).max() <= 0.05  # its own update ran
    res = run(pd(), user.FaultAfter(ZERO))
    assert res.meta["engine"] == "python" and "FaultAfter.torque" in res.meta["engine_reason"]
    assert np.all(res.tau_applied[res.t >= 0.1, 1] == 0.0)
    res = run(pd(), user.Degrading([0.0, 0.0]))
    assert res.meta["engine"] == "python" and "Degrading.diagonal" in res.meta["engine_reason"]
    late = res.t >= 0.1
    np.testing.assert_allclose(res.tau_applied[late, 1], 0.5 * res.tau[late, 1], rtol=1e-15)
    with pytest.raises(ParameterError, match="Degrading.diagonal"):
        run(pd(), user.Degrading([0.0, 0.0]), engine="compiled")


class ClippedDelivery(aa.ConstantEffectiveness):
    def apply(self, t, tau):
        return np.clip(self.diagonal(t) * tau, -1.0, 1.0)


def test_an_effectiveness_apply_override_is_what_the_plant_receives():
    res = run(pd(), ClippedDelivery([0.0, 0.0]))
    assert res.meta["engine"] == "python"
    assert np.abs(res.tau_applied).max() == 1.0 and np.abs(res.tau).max() > 10.0
    pwm = PWMActuation(ClippedDelivery([0.0, 0.0]), LinearTorqueToPWM([2.0, 1.0]))
    res = run(pd(), pwm)
    assert np.abs(res.stage_outputs["lambda_tau"]).max() == 1.0


@dataclass(frozen=True)
class OffsetEncoder(Sensor):
    def quantise(self, q):
        return super().quantise(q) + 0.1


def test_a_sensor_quantise_override_is_what_the_controller_reads():
    sensor = OffsetEncoder(counts_per_rev=4096, velocity="difference")
    res = run(pd(), ZERO, sensor=sensor, t_final=2.0)
    assert res.meta["engine"] == "python" and "OffsetEncoder.quantise" in res.meta["engine_reason"]
    # the controller tracks the offset reading: the true angle settles 0.1 rad below the reference
    assert np.mean(res.e[-200:, 1]) == pytest.approx(0.1, abs=0.02)


@dataclass
class Deadband(IdealActuation):
    def sample(self, state, t, tau, h):
        held, state, flags = super().sample(state, t, tau, h)  # no recursion through sample_stages
        return np.where(np.abs(held) < 50.0, 0.0, held), state, flags


@dataclass
class HalfDuty(PWMActuation):
    def sample(self, state, t, tau, h):
        held, state, flags = super().sample(state, t, tau, h)
        return 0.5 * held, state, flags


@pytest.mark.parametrize("conversion", [LinearTorqueToPWM([2.0, 1.0]), PolynomialTorqueToPWM([0.0, 0.3], [2.0, 1.0])])
def test_sample_overrides_in_subclasses_run_as_written(conversion):
    res = run(pd(), Deadband(ZERO))
    assert res.meta["engine"] == "python" and "Deadband.sample" in res.meta["engine_reason"]
    assert np.all((res.tau_applied == 0.0) | (np.abs(res.tau) >= 50.0))
    half, plain = run(pd(), HalfDuty(ZERO, conversion), t_final=0.05), run(pd(), PWMActuation(ZERO, conversion), t_final=0.05)
    np.testing.assert_allclose(half.duty[1], 0.5 * plain.duty[1], rtol=1e-15)
    assert np.all(np.isnan(half.stage_outputs["duty_command"]))  # its sample reports no stage outputs: unknown


def test_methods_set_on_instances_are_called():
    act = IdealActuation(ZERO)
    act.sample = lambda state, t, tau, h: (0.0 * tau, state, np.zeros((0, 2)))  # type: ignore[method-assign]
    res = run(pd(), act)
    assert res.meta["engine"] == "python" and "set on the instance" in res.meta["engine_reason"]
    assert np.abs(res.tau_applied).max() == 0.0
    pwm = PWMActuation(ZERO, LinearTorqueToPWM([2.0, 1.0]))
    object.__setattr__(pwm.conversion, "duty", lambda tau: 0.1 * tau)
    res = run(pd(), pwm, t_final=0.05)
    assert res.meta["engine"] == "python" and "LinearTorqueToPWM.duty is set on the instance" in res.meta["engine_reason"]
    np.testing.assert_allclose(res.stage_outputs["duty_command"], 0.1 * res.stage_outputs["lambda_tau"], rtol=1e-15)


@dataclass
class Named(IdealActuation):
    output_names: tuple = ("duty",)
    stage_names: tuple = ()


def test_signal_names_that_collide_are_refused_and_joint_counts_are_checked():
    with pytest.raises(ParameterError, match="actuation output: name 'duty' is taken"):
        run(pd(), Named(ZERO))
    with pytest.raises(ParameterError, match="used twice"):
        run(pd(), Named(ZERO, output_names=("clip",), stage_names=("clip",)))
    with pytest.raises(ParameterError, match="limits: has 1 joints, the model has 2"):
        run(pd(), ZERO, limits=JointLimits([-1.0], [1.0]))


def test_a_non_finite_torque_is_named_with_its_value():
    from adaptarm.errors import SimulationDiverged

    class Blows(aa.PD):
        def evaluate(self, x, t, q, dq, qd, dqd, ddqd):
            tau, dx = super().evaluate(x, t, q, dq, qd, dqd, ddqd)
            return (tau * np.inf if t >= 0.05 else tau), dx

    with pytest.raises(SimulationDiverged, match=r"t = 0.05 s: tau1 = -?inf"):
        run(Blows(ARM, kp=400, kd=40), ZERO)
