"""The README's allocation-free-form example: declared on its pure kernel, found by the compiled loop,
and the compiled run equals the Python engine's."""

import sys

import numpy as np
import pytest

from .support_readme import load_readme_example


@pytest.fixture
def example(tmp_path, capsys):
    try:
        module = load_readme_example("into-form", "readme_into_form", tmp_path)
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
