"""The README's "Writing your own controller" example runs compiled, and its state appears by name."""

import sys

import numpy as np
import pytest

from .support_readme import load_readme_example


def load_example(tmp_path):
    return load_readme_example("custom-controller", "readme_custom_controller", tmp_path)


@pytest.fixture
def example(tmp_path, capsys):
    """The README's block, loaded, and what it printed; the controller it registers is removed afterwards."""
    from adaptarm.scenarios import unregister_controller

    try:
        module = load_example(tmp_path)
        yield module, capsys.readouterr().out
    finally:
        unregister_controller("sac-integral")
        sys.modules.pop("readme_custom_controller", None)


def test_readme_custom_controller_runs_compiled_with_its_state_by_name(example):
    pytest.importorskip("numba")
    ex, printed = example
    res = ex.res
    assert res.meta["engine"] == "compiled", res.meta["engine_reason"]
    assert "compiled" in printed
    integral = res.states["integral"]
    # the state is the integral of the error: forward Euler of e over the samples
    h = res.t[1] - res.t[0]
    np.testing.assert_allclose(integral[1:], h * np.cumsum(res.e[:-1], axis=0), rtol=1e-9, atol=1e-12)
    # the same law on the Python engine, to round-off
    import adaptarm as aa

    py = aa.simulate(ex.arm, ex.ctrl, aa.thesis_ch4_trajectory(), aa.ConstantEffectiveness([-0.75, -0.75]),
                     q0=[0.5, 0.5], options=aa.SimulationOptions(t_final=10.0, engine="python"))
    np.testing.assert_allclose(res.q, py.q, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(res.states["integral"], py.states["integral"], rtol=1e-11, atol=1e-11)
    # and the integral term changes the answer (the example is not plain SAC)
    plain = aa.simulate(ex.arm, aa.SAC(ex.arm, kr=[0.55, 0.6], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35,
                                       phi_hat0=ex.arm.parameters),
                        aa.thesis_ch4_trajectory(), aa.ConstantEffectiveness([-0.75, -0.75]), q0=[0.5, 0.5],
                        options=aa.SimulationOptions(t_final=10.0))
    assert np.max(np.abs(plain.q - res.q)) > 1e-3
    df = res.to_pandas()
    assert {"integral1", "integral2"} <= set(df.columns)


def test_readme_custom_controller_registers_its_own_setting(example):
    """The block registers ``sac-integral`` with its own ``ki``: the scenario's run took ki = 2, and the
    integral term acts (ki = 0 is SAC)."""
    from adaptarm.scenarios import controller_settings, get_scenario

    example, _ = example
    assert controller_settings("sac-integral") is example.SACIntegralSettings
    assert example.run.meta["settings"]["ki"] == 2.0
    assert example.run.states["integral"].shape[1] == 2
    ch4 = get_scenario("thesis-ch4")
    sac = ch4.run(ch4.settings({"t_final": 2.0}), "sac")
    zero = ch4.run(ch4.settings({"ki": 0.0, "t_final": 2.0}), "sac-integral")
    np.testing.assert_allclose(zero.q, sac.q, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(example.run.q - sac.q)) > 1e-4
