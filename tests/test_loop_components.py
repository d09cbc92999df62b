"""The loop exists once and is open to components: both engines run the same source, user components
with kernels compile, user components without run on Python, and what each stage produced is recorded
at the source."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from adaptarm.actuators import ConstantEffectiveness
from adaptarm.actuators.chain import (
    IdealActuation,
    LinearTorqueToPWM,
    Motor,
    PWMActuation,
    RateLimiter,
    Saturation,
    TableTorqueToPWM,
)
from adaptarm.errors import ParameterError
from adaptarm.laws import PAC, SAC
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.simulation.binding import (
    PLACEHOLDER,
    TEMPLATE,
    LoopComponents,
    python_namespace,
)
from adaptarm.simulation.plant import JointLimits, Sensor
from adaptarm.trajectories import thesis_ch4_trajectory

from . import support_components as user
from .conftest import CH4_GAINS

LAM = ConstantEffectiveness([-0.5, -0.4])


def run(arm, ctrl, act, engine="auto", t_final=1.0, **kw):
    return simulate(arm, ctrl, thesis_ch4_trajectory(), act, [0.5, 0.5],
                    options=SimulationOptions(t_final=t_final, engine=engine), **kw)


def test_both_engines_run_the_one_loop_source(arm):
    parts = LoopComponents(arm, SAC(arm, **CH4_GAINS), thesis_ch4_trajectory(), IdealActuation(LAM))
    python_loop = python_namespace(parts)["loop"]
    assert python_loop.__code__.co_filename == str(TEMPLATE)  # the Python engine executes the file itself
    pytest.importorskip("numba")
    from adaptarm.simulation import compiled

    module, _where = compiled.loop_module(parts)
    generated = Path(module.__file__).read_text()
    template = TEMPLATE.read_text()
    # the compiled engine's module is the same file with the placeholder replaced by the kernels' imports
    head, tail = template.split(PLACEHOLDER)
    head = head.replace("COMPILE = False", "COMPILE = True").replace("CACHE = False", "CACHE = True")
    assert generated.startswith(head) and generated.endswith(tail)
    imports = generated[len(head): len(generated) - len(tail)].splitlines()
    aliases = {line.rsplit(" as ", 1)[1] for line in imports if line.startswith("from ")}
    absent = {line.split(" = ")[0] for line in imports if line.endswith(" = None")}  # optional kernels not given
    assert absent == {k for k, fn in parts.kernels().items() if fn is None}
    assert aliases | absent == set(parts.kernels()) and len(imports) == len(aliases) + len(absent)


def test_user_actuation_with_kernels_runs_compiled_and_records_its_stages(arm):
    pytest.importorskip("numba")
    act = user.KernelDropout(LAM)
    ctrl = PAC(arm, gamma_delta=25.0, delta_min=-0.8, delta_max=-0.1, **CH4_GAINS)
    fast, ref = run(arm, ctrl, act), run(arm, ctrl, act, engine="python")
    assert fast.meta["engine"] == "compiled", fast.meta["engine_reason"]
    for name in ("q", "tau", "tau_applied", "delta_hat", "lyapunov"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-11, atol=1e-11, err_msg=name)
    off = (fast.t >= 0.3) & (fast.t < 0.6)
    np.testing.assert_array_equal(fast.stage_flags["dropout"][:, 0], off.astype(float))
    np.testing.assert_array_equal(fast.stage_outputs["lambda_tau"], (1.0 + LAM.delta(0.0)) * fast.tau)
    assert np.all(fast.tau_applied[off, 0] == 0.0) and np.all(fast.tau_applied[~off, 0] != 0.0)
    np.testing.assert_array_equal(fast.duty, fast.tau_applied)  # its torque kernel delivers what it held


def test_pwm_stage_outputs_are_recorded_and_chain_together(arm):
    act = PWMActuation(LAM, LinearTorqueToPWM([2.0, 1.0]), Saturation(0.05), RateLimiter(5.0))
    for engine in ("python", "auto"):
        if engine == "auto":
            pytest.importorskip("numba")
        res = run(arm, SAC(arm, **CH4_GAINS), act, engine=engine)
        out = res.stage_outputs
        np.testing.assert_allclose(out["lambda_tau"], (1.0 + LAM.delta(0.0)) * res.tau, rtol=1e-15)
        np.testing.assert_allclose(out["duty_command"], act.conversion.duty(out["lambda_tau"]), rtol=1e-14)
        np.testing.assert_array_equal(out["duty_saturated"], np.clip(out["duty_command"], -0.05, 0.05))
        np.testing.assert_array_equal(res.stage_flags["saturation"], (out["duty_saturated"] != out["duty_command"]))
        previous = np.vstack((act.init()[None, :], res.duty[:-1]))
        step = 5.0 * 1e-3
        np.testing.assert_allclose(res.duty, np.clip(out["duty_saturated"], previous - step, previous + step), rtol=1e-14)
        assert res.stage_fraction("saturation")[0] > 0.03 and res.stage_fraction("rate_limit")[0] > 0.0
        np.testing.assert_allclose(res.tau_applied, act.motor.torque(res.duty, res.dq), rtol=1e-14)


def test_stage_outputs_survive_save_and_load(arm, tmp_path):
    from adaptarm.simulation import SimulationResult

    act = PWMActuation(LAM, LinearTorqueToPWM([2.0, 1.0]))
    res = run(arm, SAC(arm, **CH4_GAINS), act, t_final=0.2)
    back = SimulationResult.load(res.save(tmp_path))
    assert list(back.stage_outputs) == list(res.stage_outputs) == ["lambda_tau", "duty_command", "duty_saturated"]
    for name, values in res.stage_outputs.items():
        np.testing.assert_array_equal(back.stage_outputs[name], values)
    assert back.signals() == res.signals() and "duty_command2" in back.signals()["duty_command"]


@pytest.mark.parametrize("make", [
    lambda lam: PWMActuation(lam, TableTorqueToPWM([0.0, 10.0], [0.0, 0.5])),
    lambda lam: PWMActuation(lam, LinearTorqueToPWM([2.0, 1.0]), motor=type("SlowMotor", (Motor,), {})(servos=(2.0, 1.0))),
])
def test_chain_stages_without_kernels_run_on_python_and_say_so(arm, make):
    pytest.importorskip("numba")
    act = make(LAM)
    res = run(arm, SAC(arm, **CH4_GAINS), act, t_final=0.3)
    assert res.meta["engine"] == "python"
    assert "no compiled kernel" in res.meta["engine_reason"]
    with pytest.raises(ParameterError, match="no compiled kernel"):
        run(arm, SAC(arm, **CH4_GAINS), act, engine="compiled", t_final=0.3)
    if isinstance(act.conversion, TableTorqueToPWM):  # the stage objects ran, in the kernel's order
        np.testing.assert_allclose(res.stage_outputs["duty_command"], act.conversion.duty(res.stage_outputs["lambda_tau"]))


@dataclass
class HalvedIdeal(IdealActuation):
    """An override of ``sample`` under a class that has kernels: the override must be what runs."""

    def sample(self, state, t, tau, h):
        return 0.5 * tau, state, np.zeros((0, tau.shape[0]))


def test_a_sample_override_under_a_kernel_class_runs_as_written(arm):
    ctrl = SAC(arm, **CH4_GAINS)
    res = run(arm, ctrl, HalvedIdeal(LAM), t_final=0.3)
    assert res.meta["engine"] == "python" and "HalvedIdeal.sample" in res.meta["engine_reason"]
    np.testing.assert_allclose(res.tau_applied, (1.0 + LAM.delta(0.0)) * 0.5 * res.tau, rtol=1e-15)


def test_sensor_with_difference_velocity_and_joint_limits_compile_and_agree(arm):
    pytest.importorskip("numba")
    sensor = Sensor(counts_per_rev=4096, velocity="difference", cutoff_hz=30.0)
    limits = JointLimits([0.45, 0.3], [1.0, 1.5])  # q starts at 0.5 and falls towards qd(0) = 0
    ctrl = SAC(arm, **CH4_GAINS)
    fast = run(arm, ctrl, LAM, sensor=sensor, limits=limits, t_final=1.5)
    ref = run(arm, ctrl, LAM, engine="python", sensor=sensor, limits=limits, t_final=1.5)
    assert fast.meta["engine"] == "compiled", fast.meta["engine_reason"]
    assert min(fast.stage_fraction("joint_limit")) > 0.0  # both stops were reached
    for name in ("q", "dq", "tau", "phi_hat"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-10, atol=1e-10, err_msg=name)
    np.testing.assert_array_equal(fast.stage_flags["joint_limit"], ref.stage_flags["joint_limit"])
