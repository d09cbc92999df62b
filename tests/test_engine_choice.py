"""``engine="auto"`` never substitutes one law for another: it compiles only what has a compiled kernel,
says which component kept a run on Python, and the loop records the torque it actually delivered."""

from dataclasses import dataclass

import numpy as np
import pytest

from adaptarm.actuators import ConstantEffectiveness, StepFault, TimeVaryingEffectiveness
from adaptarm.actuators.chain import Actuation, IdealActuation
from adaptarm.errors import ParameterError
from adaptarm.laws import SAC
from adaptarm.models.base import KernelModel, ModelKernels
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.trajectories import thesis_ch4_trajectory

from .conftest import CH4_GAINS

LAM = ConstantEffectiveness([-0.5, -0.5])


class SigmaSAC(SAC):
    """SAC with sigma-modification, ``phi_hat' = Gamma (Yd^T r - sigma phi_hat)``, written in Python only."""

    sigma = 5.0

    def evaluate(self, x, t, q, dq, qd, dqd, ddqd):
        tau, dx = super().evaluate(x, t, q, dq, qd, dqd, ddqd)
        return tau, dx - self.sigma * self.gamma_phi * x


def run(arm, ctrl, engine="auto", lam=LAM, **opts):
    return simulate(arm, ctrl, thesis_ch4_trajectory(), lam, [0.5, 0.5],
                    options=SimulationOptions(t_final=1.0, engine=engine, **opts))


def test_subclass_overriding_evaluate_runs_on_python_with_its_own_answer(arm):
    pytest.importorskip("numba")
    plain = run(arm, SAC(arm, **CH4_GAINS))
    sigma = run(arm, SigmaSAC(arm, **CH4_GAINS))
    assert plain.meta["engine"] == "compiled" and sigma.meta["engine"] == "python"
    assert "SigmaSAC.evaluate" in sigma.meta["engine_reason"]
    assert np.max(np.abs(sigma.phi_hat - plain.phi_hat)) > 1e-3  # its own law, not SAC's
    reference = run(arm, SigmaSAC(arm, **CH4_GAINS), engine="python")
    np.testing.assert_array_equal(sigma.phi_hat, reference.phi_hat)
    with pytest.raises(ParameterError, match="SigmaSAC.evaluate"):
        run(arm, SigmaSAC(arm, **CH4_GAINS), engine="compiled")


def test_method_replaced_on_the_instance_is_not_compiled(arm):
    pytest.importorskip("numba")
    ctrl = SAC(arm, **CH4_GAINS)
    base = ctrl.evaluate
    ctrl.evaluate = lambda *a: (0.5 * base(*a)[0], base(*a)[1])  # type: ignore[method-assign]
    res = run(arm, ctrl)
    assert res.meta["engine"] == "python" and "set on the instance" in res.meta["engine_reason"]


def _python_only(fn):
    # a plain (unregistered) Python function: numba's nopython mode cannot call it
    def wrapped(*args):
        return fn(*args)
    return wrapped


def test_user_model_with_plain_python_kernels_falls_back_without_traceback(arm):
    pytest.importorskip("numba")
    kernels = ModelKernels(*[None if k is None else _python_only(k) for k in arm.kernels])
    user = KernelModel(name="user-arm", n_joints=2, theta=arm.theta, theta_names=arm.theta_names, kernels=kernels,
                       parameter_names=arm.parameter_names)
    res = run(user, SAC(user, **CH4_GAINS))
    assert res.meta["engine"] == "python" and "user-arm" in res.meta["engine_reason"]
    np.testing.assert_allclose(res.q, run(arm, SAC(arm, **CH4_GAINS), engine="python").q, rtol=1e-12, atol=1e-12)
    with pytest.raises(ParameterError, match="cannot be compiled by numba"):
        run(user, SAC(user, **CH4_GAINS), engine="compiled")


@dataclass
class Dropout(Actuation):
    """Joint 1 delivers nothing between t_off and t_on (a user actuation with time-varying output)."""

    effectiveness: ConstantEffectiveness
    t_off: float = 0.3
    t_on: float = 0.6

    def sample(self, state, t, tau, h):
        return np.asarray(tau, float).copy(), state, np.zeros((0, tau.shape[0]))

    def torque(self, t, held, dq):
        out = self.effectiveness.apply(t, held)
        if self.t_off <= t < self.t_on:
            out = out.copy()
            out[0] = 0.0
        return out

    def describe(self):
        return {"kind": "dropout", "t_off": self.t_off, "t_on": self.t_on}


def test_recorded_delivered_torque_is_what_the_actuation_delivered(arm):
    act = Dropout(LAM)
    res = run(arm, SAC(arm, **CH4_GAINS), lam=act)
    assert res.meta["engine"] == "python" and "Dropout" in res.meta["engine_reason"]
    for k, t in enumerate(res.t):
        np.testing.assert_array_equal(res.tau_applied[k], act.torque(t, res.tau[k], res.dq[k]))
    off = (res.t >= 0.3) & (res.t < 0.6)
    assert np.all(res.tau_applied[off, 0] == 0.0) and np.all(res.tau_applied[~off, 0] != 0.0)
    # ist_applied integrates what was delivered: the dropout window is missing from it
    full = np.sum(res.tau_applied[:-1, 0] ** 2) * 1e-3
    assert res.metrics.ist_applied[0] == pytest.approx(full, rel=1e-12)


@pytest.mark.parametrize("lam", [
    TimeVaryingEffectiveness(lambda t: [-0.5 + 0.3 * np.sin(5 * t), -0.2], 2),
    StepFault([0.0, 0.0], [-0.6, -0.3], t_fault=0.4),
])
def test_delivered_torque_follows_a_time_varying_effectiveness(arm, lam):
    for mode in ("sampled", "continuous"):
        res = run(arm, SAC(arm, **CH4_GAINS), lam=lam, mode=mode)
        want = np.array([lam.apply(t, tau) for t, tau in zip(res.t, res.tau, strict=True)])
        np.testing.assert_allclose(res.tau_applied, want, rtol=1e-14, atol=0)
    assert IdealActuation(lam).n_joints == 2


CACHE_PROBE = """
import sys
from adaptarm.scenarios import get_scenario
from adaptarm.actuators.chain import IdealActuation
from adaptarm.simulation import compiled
from adaptarm.simulation.binding import LoopComponents
sc = get_scenario("thesis-ch4")
res = sc.run(sc.settings({"t_final": 0.2, "engine": "compiled"}), "pac")
setup = sc.build(sc.settings(), "pac")
parts = LoopComponents(setup.model, setup.controller, setup.trajectory, IdealActuation(setup.effectiveness))
module, where = compiled.loop_module(parts)
loop = module.loop
print(sum(loop.stats.cache_hits.values()), sum(loop.stats.cache_misses.values()), where)
"""


def test_a_second_process_loads_the_compiled_loop_from_disk(tmp_path):
    pytest.importorskip("numba")
    import os
    import subprocess
    import sys

    env = dict(os.environ, ADAPTARM_CACHE_DIR=str(tmp_path))
    outs = [subprocess.run([sys.executable, "-c", CACHE_PROBE], env=env, capture_output=True, text=True, check=True)
            for _ in range(2)]
    first, second = (o.stdout.split(maxsplit=2) for o in outs)
    assert "Cannot cache" not in outs[0].stderr  # numba would otherwise silently compile every time
    assert first[0] == "0" and int(first[1]) >= 1  # compiled
    assert int(second[0]) >= 1 and second[1] == "0"  # loaded, nothing compiled
    assert str(tmp_path) in second[2]


def test_parameters_do_not_recompile_and_unnamed_kernels_compile_in_memory(arm):
    pytest.importorskip("numba")
    from adaptarm.laws import BAC
    from adaptarm.simulation import compiled

    for gamma, delta in ((25.0, -0.75), (250.0, -0.3)):
        res = run(arm, BAC(arm, gamma_delta=gamma, delta_min=-0.8, delta_max=-0.2, **CH4_GAINS),
                  lam=ConstantEffectiveness([delta, delta]))
        assert res.meta["engine"] == "compiled"
    from adaptarm.simulation.binding import LoopComponents

    ctrl = BAC(arm, gamma_delta=1.0, delta_min=-0.8, delta_max=-0.2, **CH4_GAINS)
    parts = LoopComponents(arm, ctrl, thesis_ch4_trajectory(), IdealActuation(LAM))
    loop = compiled.loop_module(parts)[0].loop
    assert len(loop.signatures) == 1  # one specialisation for both gains and deficiencies
    # kernels that cannot be imported by name (here: re-registered closures) are compiled in memory
    from adaptarm._kernel import kernel

    closures = ModelKernels(*[kernel(_python_only(k)) for k in arm.kernels])
    user = KernelModel(name="closures", n_joints=2, theta=arm.theta, theta_names=arm.theta_names, kernels=closures,
                       parameter_names=arm.parameter_names)
    _, where = compiled.loop_module(LoopComponents(user, SAC(user, **CH4_GAINS), thesis_ch4_trajectory(),
                                                   IdealActuation(LAM)))
    assert where.startswith("in memory")


@pytest.mark.parametrize("name", ["sac", "bac", "pac", "pd"])
def test_compiled_controller_step_equals_evaluate_then_advance(name, rng):
    pytest.importorskip("numba")
    from adaptarm.scenarios import get_scenario
    from adaptarm.simulation.compiled import controller_step_function

    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings(), name)
    ctrl = setup.controller
    step = controller_step_function(ctrl)
    x = ctrl.init()
    for k in range(50):
        t = 0.002 * k
        q, dq = rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2)
        qd, dqd, ddqd = setup.trajectory.evaluate(t)
        tau, x_next, hits = step(x, q, dq, qd, dqd, ddqd, 0.002)
        want_tau, dx = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        want_x, want_hits = ctrl.advance(x, dx, 0.002)
        np.testing.assert_allclose(tau, want_tau, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x_next, want_x, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(hits, want_hits)
        x = x_next


def test_compiled_controller_step_refuses_a_law_without_kernel(arm):
    from adaptarm.simulation.compiled import controller_step_function

    with pytest.raises(ParameterError, match="SigmaSAC.evaluate"):
        controller_step_function(SigmaSAC(arm, **CH4_GAINS))


def test_compiled_controller_and_pwm_chain_step_equals_the_objects(rng):
    pytest.importorskip("numba")
    from adaptarm.scenarios import get_scenario
    from adaptarm.simulation.compiled import controller_step_function

    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings(), "bac")
    ctrl, act = setup.controller, setup.effectiveness
    step = controller_step_function(ctrl, act)
    x, duty, state = ctrl.init(), act.init(), act.init()
    saturated = 0.0
    for k in range(200):
        t = 0.002 * k
        q, dq = rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)
        qd, dqd, ddqd = setup.trajectory.evaluate(t)
        tau, x_next, hits, held, duty, outputs, flags = step(x, q, dq, qd, dqd, ddqd, 0.002, t, duty)
        want_tau, dx = ctrl.evaluate(x, t, q, dq, qd, dqd, ddqd)
        want_x, _ = ctrl.advance(x, dx, 0.002)
        want_held, state, want_outputs, want_flags = act.sample_stages(state, t, want_tau, 0.002)
        np.testing.assert_allclose(tau, want_tau, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(x_next, want_x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(held, want_held, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(duty, state, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(outputs, want_outputs, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(flags, want_flags)
        saturated += flags.sum()
        x = x_next
    assert saturated > 0  # the random states drive the chain into its limits: the flags were exercised


def test_compiled_code_that_no_longer_matches_the_python_kernels_is_not_used(arm):
    pytest.importorskip("numba")
    from . import support_gain_law as user

    ctrl = user.ScaledSAC(arm, **CH4_GAINS)
    first = run(arm, ctrl)
    assert first.meta["engine"] == "compiled"
    user.GAIN = 2.0  # the compiled law still has 1.0 baked in
    try:
        second = run(arm, ctrl)
        assert second.meta["engine"] == "python" and "first samples differs" in second.meta["engine_reason"]
        np.testing.assert_allclose(second.tau[0], 2.0 * first.tau[0], rtol=1e-12)  # the user's law, now
        with pytest.raises(ParameterError, match="first samples differs"):
            run(arm, ctrl, engine="compiled")
    finally:
        user.GAIN = 1.0


def test_a_component_method_replaced_on_the_instance_keeps_the_run_on_python(arm):
    pytest.importorskip("numba")
    lam = ConstantEffectiveness([-0.5, -0.5])
    lam.delta = lambda t: np.array([-0.5, -0.5]) if t < 0.2 else np.array([-0.9, -0.9])  # type: ignore[method-assign]
    res = run(arm, SAC(arm, **CH4_GAINS), lam=lam)
    assert res.meta["engine"] == "python" and "ConstantEffectiveness.delta" in res.meta["engine_reason"]


def test_continuous_mode_compiles_the_loop_sources_derivative_and_agrees_with_python(arm):
    """The continuous closed loop (``continuous_rhs`` of the loop source) compiled and as Python: the
    same solver steps, so the same solution to round-off; and a component without kernels keeps the
    run on Python, saying why, or refuses 'compiled'."""
    pytest.importorskip("numba")
    from adaptarm.laws import PAC

    ctrl = PAC(arm, gamma_delta=25.0, delta_min=-0.8, delta_max=-0.1, **CH4_GAINS)
    fast = run(arm, ctrl, engine="auto", mode="continuous")
    slow = run(arm, ctrl, engine="python", mode="continuous")
    assert fast.meta["engine"] == "compiled" and fast.meta["engine_reason"] is None
    assert slow.meta["engine"] == "python" and slow.meta["engine_reason"] == "engine='python' requested"
    # round-off differences can move the adaptive solver's step choices: agreement is to its tolerances
    # (rtol 1e-8, atol 1e-10) with room for their growth over the run, relative to each signal's peak
    for name in ("q", "dq", "phi_hat", "delta_hat"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b)), name
    lam = ConstantEffectiveness([-0.5, -0.5])
    lam.delta = lambda t: np.array([-0.5, -0.5])  # type: ignore[method-assign]
    res = run(arm, SAC(arm, **CH4_GAINS), lam=lam, mode="continuous")
    assert res.meta["engine"] == "python" and "ConstantEffectiveness.delta" in res.meta["engine_reason"]
    with pytest.raises(ParameterError, match="'compiled' cannot run"):
        run(arm, SAC(arm, **CH4_GAINS), lam=lam, engine="compiled", mode="continuous")

    class Clipped(ConstantEffectiveness):  # a user's own apply: continuous mode delivers through it too
        def apply(self, t, tau):
            return np.clip(super().apply(t, tau), -0.5, 0.5)

    plain = run(arm, SAC(arm, **CH4_GAINS), lam=ConstantEffectiveness([-0.5, -0.5]), mode="continuous")
    clipped = run(arm, SAC(arm, **CH4_GAINS), lam=Clipped([-0.5, -0.5]), mode="continuous")
    assert clipped.meta["engine"] == "python" and "Clipped.apply" in clipped.meta["engine_reason"]
    assert np.max(np.abs(clipped.q - plain.q)) > 1e-3 and np.max(np.abs(clipped.tau_applied)) <= 0.5 + 1e-12


def test_user_trajectory_and_effectiveness_with_kernels_run_compiled_and_agree(arm):
    pytest.importorskip("numba")
    from adaptarm.laws import PAC

    from . import support_components as user

    traj = user.Chirp([0.5, 0.8], 1.0, 0.2)
    lam = user.Fading([-0.2, -0.3], [-0.7, -0.6], 0.5)
    ctrl = PAC(arm, gamma_delta=25.0, delta_min=-0.8, delta_max=-0.1, **CH4_GAINS)
    out = [simulate(arm, ctrl, traj, lam, [0.1, 0.1], options=SimulationOptions(t_final=1.0, engine=e))
           for e in ("auto", "python")]
    assert out[0].meta["engine"] == "compiled", out[0].meta["engine_reason"]
    for name in ("q", "tau", "tau_applied", "delta_hat"):
        np.testing.assert_allclose(getattr(out[0], name), getattr(out[1], name), rtol=1e-11, atol=1e-11, err_msg=name)
    np.testing.assert_allclose(out[0].delta[-1], lam.delta(1.0), rtol=1e-14)


def test_stale_compiled_effectiveness_is_caught_by_the_first_samples_guard(arm):
    pytest.importorskip("numba")
    from . import support_components as user

    traj = user.Chirp([0.5, 0.8], 1.0, 0.2)
    lam = user.Fading([-0.2, -0.3], [-0.7, -0.6], 0.5)
    ctrl = SAC(arm, **CH4_GAINS)
    opts = SimulationOptions(t_final=0.5, engine="auto")
    assert simulate(arm, ctrl, traj, lam, [0.1, 0.1], options=opts).meta["engine"] == "compiled"
    user.SCALE = 0.5  # delivered torque changes; the commanded torque at t = 0 does not
    try:
        res = simulate(arm, ctrl, traj, lam, [0.1, 0.1], options=opts)
        assert res.meta["engine"] == "python" and "first samples differs" in res.meta["engine_reason"]
    finally:
        user.SCALE = 1.0


def test_compiled_controller_step_takes_any_float_vectors_and_refuses_a_wrong_length():
    """The step calls the compiled code without numba's dispatch, so it converts what it is given
    (a strided view, integers) to the types that code was compiled for, and refuses a vector of the
    wrong length, naming it (the compiled code would read past its end)."""
    pytest.importorskip("numba")
    from adaptarm.scenarios import get_scenario
    from adaptarm.simulation.compiled import controller_step_function

    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings(), "pac")
    ctrl, act = setup.controller, setup.effectiveness
    step = controller_step_function(ctrl, act)
    x, state = ctrl.init(), act.init()
    qd, dqd, ddqd = setup.trajectory.evaluate(0.3)
    q = np.array([0.1, 0.0, -0.2, 0.0])[::2]  # a strided view
    want = step(x, np.array([0.1, -0.2]), np.zeros(2), qd, dqd, ddqd, 0.002, 0.3, state)
    got = step(x, q, np.zeros(2, dtype=int), qd, dqd, ddqd, 0.002, 0.3, state)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ParameterError, match=r"^dq: must be a vector of 2 entries, got shape \(3,\)"):
        step(x, q, np.zeros(3), qd, dqd, ddqd, 0.002, 0.3, state)
    with pytest.raises(ParameterError, match="^x: must be a vector"):
        step(x[:-1], q, np.zeros(2), qd, dqd, ddqd, 0.002, 0.3, state)
