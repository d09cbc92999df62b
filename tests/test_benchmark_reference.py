"""The benchmark's hand-written loop (benchmarks/handwritten_ch4.py) is the same system as adaptarm's
sampled-data PAC run, so ``make bench`` compares like with like."""

import importlib.util
from pathlib import Path

import numpy as np

from adaptarm.scenarios import get_scenario

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "handwritten_ch4.py"


def load():
    spec = importlib.util.spec_from_file_location("handwritten_ch4", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_handwritten_loop_reproduces_adaptarm_sampled_pac():
    hand = load()
    sc = get_scenario("thesis-ch4")
    s = sc.settings({"t_final": 0.5, "engine": "python"})
    res = sc.run(s, "pac")
    setup = sc.build(s, "pac")
    ctrl = setup.controller
    q, tau, d = hand.run_pac(
        500, 1e-3, tuple(setup.model.theta), tuple(ctrl.phi_hat0), -0.75,
        (0.55, 0.6, 1.5, 0.5, 0.35, 0.55, 25.0), (-0.77, -0.5, 0.01),
    )
    np.testing.assert_allclose(q, res.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau, res.tau, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(d, res.delta_hat, rtol=0, atol=1e-12)
    assert np.max(np.abs(np.diff(d, axis=0))) > 0  # the estimate did move: the comparison is not idle
