"""The loop's data model (simulation/loop_data.py): records declared once, the period's two halves
shared by the offline loop, the hardware runner and the sim backend, and stage signals by name."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from adaptarm.actuators.chain import PWMActuation
from adaptarm.hardware import SimBackend, build_setup, load_log, parse_config, run
from adaptarm.simulation import SimulationOptions, simulate
from adaptarm.simulation import binding as B
from adaptarm.simulation import loop_data as D
from adaptarm.simulation import simulator as S

BASE = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 0.1, "soft_start": 0.0, "log_chunk": 20,
        "engine": "python"}


def test_records_allocation_and_memory_estimate_follow_the_one_table():
    sizes = D.Sizes(n_joints=3, n_state=9, n_bounded=3, n_outputs=2, n_flags=1, record_inertia=False)
    records = D.allocate_records(sizes, 11)
    assert records._fields == tuple(r.name for r in D.RECORDS)
    assert records.inertia.shape == (0, 3, 3) and records.outputs.shape == (11, 2, 3) and records.x.shape == (11, 9)
    assert D.record_bytes(sizes, 11) == sum(a.nbytes for a in records)
    with_inertia = sizes._replace(record_inertia=True)
    assert D.record_bytes(with_inertia, 11) - D.record_bytes(sizes, 11) == 8 * 11 * 9
    for n, every in ((10, 3), (9, 3), (0, 1), (7, 100)):
        assert D.recorded_rows(n, every) == D.recorded_samples(n, every).shape[0]


def _counting(calls: list[str], namespace: dict) -> dict:
    """The Python loop namespace with its two halves counted (the loop, and the allocating forms the
    runner and the backend call, read them as globals)."""
    for name in ("sample_period_into", "integrate_period_into"):
        real = namespace[name]

        def counted(*args, _real=real, _name=name):
            calls.append(_name)
            return _real(*args)

        namespace[name] = counted
    return namespace


def test_the_offline_loop_the_runner_and_the_sim_backend_call_the_same_two_halves(tmp_path, monkeypatch):
    real = B.python_namespace
    calls: list[str] = []
    monkeypatch.setattr(B, "python_namespace", lambda parts: _counting(calls, real(parts)))
    monkeypatch.setattr(S, "python_namespace", lambda parts: _counting(calls, real(parts)))
    cfg = parse_config(BASE)
    setup = build_setup(cfg)
    opts = setup.options.model_copy(update={"t_final": 0.1, "engine": "python"})
    n_samples = opts.n_samples
    simulate(setup.model, setup.controller, setup.trajectory, setup.effectiveness, setup.q0, setup.dq0, opts,
             sensor=setup.sensor, limits=setup.limits)
    # every sample is sampled; every period but the last is integrated
    assert calls.count("sample_period_into") == n_samples + 1 and calls.count("integrate_period_into") == n_samples
    calls.clear()
    backend = SimBackend(setup, engine="python", record=False)
    outcome = run(cfg, backend, None, setup=setup, paced=False)
    assert outcome.status == "completed"
    cycles = int(round(cfg.duration / setup.options.period)) + 1
    # the runner samples once a cycle (and once to warm up); the backend integrates before each read but
    # the first (and once at open, on a copy, to load its code)
    assert calls.count("sample_period_into") == cycles + 1 and calls.count("integrate_period_into") == cycles


@dataclasses.dataclass
class MarginPWM(PWMActuation):
    """The PWM chain with one more stage output and flag, declared here and nowhere else."""

    output_names: tuple[str, ...] = (*PWMActuation.output_names, "duty_margin")
    stage_names: tuple[str, ...] = (*PWMActuation.stage_names, "near_limit")

    def sample_stages(self, state, t, tau, h):
        duty, state, outputs, flags = super().sample_stages(state, t, tau, h)
        margin = self.saturation.limit - np.abs(duty)
        return duty, state, np.vstack((outputs, margin)), np.vstack((flags, (margin < 0.1).astype(float)))


def test_a_stage_output_and_flag_declared_once_appear_by_name_in_result_trace_and_log(tmp_path):
    cfg = parse_config({**BASE, "duration": 0.4})
    setup = build_setup(cfg)
    act = setup.effectiveness
    margin = MarginPWM(effectiveness=act.effectiveness, conversion=act.conversion, saturation=act.saturation,
                       rate_limiter=act.rate_limiter, motor=act.motor)
    setup = dataclasses.replace(setup, effectiveness=margin)
    opts = setup.options.model_copy(update={"t_final": 0.4, "engine": "auto"})
    res = simulate(setup.model, setup.controller, setup.trajectory, margin, setup.q0, setup.dq0, opts,
                   sensor=setup.sensor, limits=setup.limits)
    assert res.meta["engine"] == "python" and "sample_stages" in res.meta["engine_reason"]  # said, not hidden
    want = margin.saturation.limit - np.abs(res.duty)
    np.testing.assert_allclose(res.stage_outputs["duty_margin"], want, rtol=0, atol=1e-15)
    assert res.stage_flags["near_limit"].shape == res.q.shape
    res.save(tmp_path / "offline")
    trace = pd.read_parquet(tmp_path / "offline" / "trace.parquet")
    assert {"duty_margin1", "duty_margin2", "near_limit1", "near_limit2"} <= set(trace.columns)
    np.testing.assert_allclose(trace["duty_margin1"].to_numpy(), want[:, 0], rtol=0, atol=1e-15)
    outcome = run(cfg, SimBackend(setup, engine="python", record=False), tmp_path / "log", setup=setup, paced=False)
    assert outcome.status == "completed"
    log = load_log(tmp_path / "log")  # the scenario's own chain rebuilt: columns read by the names the log recorded
    np.testing.assert_allclose(log.stage_outputs["duty_margin"], margin.saturation.limit - np.abs(log.duty),
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(log.stage_flags["near_limit"], (log.stage_outputs["duty_margin"] < 0.1) * 1.0)
    # the unpaced log is the offline run, sample for sample
    np.testing.assert_allclose(log.stage_outputs["duty_margin"], res.stage_outputs["duty_margin"][: log.t.shape[0]],
                               rtol=1e-9, atol=1e-12)


def test_divergence_is_reported_by_the_signals_name(arm):
    from adaptarm.actuators import ConstantEffectiveness
    from adaptarm.errors import SimulationDiverged
    from adaptarm.laws import PD
    from adaptarm.trajectories import thesis_ch4_trajectory

    for engine in ("python", "compiled"):
        if engine == "compiled":
            pytest.importorskip("numba")
        with pytest.raises(SimulationDiverged, match=r"dq\d"):
            simulate(arm, PD(arm, kp=4e6, kd=4e4), thesis_ch4_trajectory(), ConstantEffectiveness([0.0, 0.0]),
                     q0=[0.5, 0.5], options=SimulationOptions(t_final=1.0, engine=engine, state_bound=50.0))


def test_a_component_output_of_the_wrong_shape_is_refused_in_both_engines(arm):
    from adaptarm.actuators import ConstantEffectiveness
    from adaptarm.actuators.chain import IdealActuation
    from adaptarm.errors import ParameterError
    from adaptarm.laws import SAC
    from adaptarm.trajectories import thesis_ch4_trajectory

    from .conftest import CH4_GAINS

    class OneTorque(IdealActuation):
        def torque(self, t, held, dq):
            return np.array([1.0])

    class ShortDerivative(SAC):
        def evaluate(self, x, t, q, dq, qd, dqd, ddqd):
            tau, dx = super().evaluate(x, t, q, dq, qd, dqd, ddqd)
            return tau, dx[:1]

    lam = ConstantEffectiveness([0.0, 0.0])
    cases = [(SAC(arm, **CH4_GAINS), OneTorque(lam), "actuation", r"OneTorque gives the delivered torque of shape \(1,\), expected \(2,\)"),
             (ShortDerivative(arm, **CH4_GAINS), lam, "controller", r"state derivative \(evaluate\) of shape \(1,\), expected \(5,\)")]
    for ctrl, act, role, says in cases:
        for engine, mode in (("python", "sampled"), ("auto", "sampled"), ("auto", "continuous")):
            with pytest.raises(ParameterError, match=says) as err:
                simulate(arm, ctrl, thesis_ch4_trajectory(), act, q0=[0.5, 0.5],
                         options=SimulationOptions(t_final=0.1, engine=engine, mode=mode))
            assert err.value.parameter == role
