"""The README's allocation-free-form example: declared on its pure kernel, found by the compiled loop,
and the compiled run equals the Python engine's."""

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture
def example(tmp_path, capsys):
    block = re.search(r"<!-- example: into-form -->\n```python\n(.*?)```", README.read_text(), re.S)
    assert block, "the README lost its into-form example"
    path = tmp_path / "readme_into_form.py"
    path.write_text(block.group(1))
    spec = importlib.util.spec_from_file_location("readme_into_form", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["readme_into_form"] = module  # importable by name, as from a user's file
    try:
        spec.loader.exec_module(module)
        yield module, capsys.readouterr().out
    finally:
        sys.modules.pop("readme_into_form", None)


def test_readme_into_form_is_declared_and_the_compiled_run_equals_python(example):
    pytest.importorskip("numba")
    import adaptarm as aa
    from adaptarm._kernel import into_form_of

    module, printed = example
    assert into_form_of(module.hold) is module.hold_into
    assert printed.split()[0] == "compiled" and module.res.meta["engine"] == "compiled"
    traj = module.Hold([0.3, -0.2])
    np.testing.assert_array_equal(np.array(traj.evaluate(1.0)), [[0.3, -0.2], [0.0, 0.0], [0.0, 0.0]])
    arm = aa.two_link_imi()
    python = aa.simulate(arm, aa.PD(arm, kp=[50.0, 30.0], kd=[10.0, 6.0]), traj, aa.ConstantEffectiveness([-0.5, -0.5]),
                         q0=[0.0, 0.0], options=aa.SimulationOptions(t_final=2.0, engine="python"))
    np.testing.assert_allclose(module.res.q, python.q, rtol=1e-10, atol=1e-12)
    assert abs(module.res.e[-1]).max() < 0.1  # the PD law holds the posture (a steady error under gravity-free load)
