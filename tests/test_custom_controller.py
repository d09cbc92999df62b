"""The README's "Writing your own controller" example runs compiled, and its state appears by name."""

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def load_example(tmp_path):
    text = README.read_text()
    block = re.search(r"<!-- example: custom-controller -->\n```python\n(.*?)```", text, re.S)
    assert block, "the README lost its custom-controller example"
    path = tmp_path / "readme_custom_controller.py"
    path.write_text(block.group(1))
    spec = importlib.util.spec_from_file_location("readme_custom_controller", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["readme_custom_controller"] = module  # importable by name, as from a user's file
    spec.loader.exec_module(module)
    return module


def test_readme_custom_controller_runs_compiled_with_its_state_by_name(tmp_path, capsys):
    pytest.importorskip("numba")
    ex = load_example(tmp_path)
    res = ex.res
    assert res.meta["engine"] == "compiled", res.meta["engine_reason"]
    assert "compiled" in capsys.readouterr().out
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
