"""What the engine skips per run, and why skipping it changes nothing: the Lyapunov function computed on
first read, the argument-type check of a compiled call, and a sweep's settings checked once per point."""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm._kernel import HAVE_NUMBA
from adaptarm.scenarios import get_scenario


def test_the_lyapunov_function_is_computed_on_first_read_and_equals_the_closed_form():
    sc = get_scenario("thesis-ch4")
    res = sc.run(sc.settings({"t_final": 0.5}), "pac")
    assert callable(res.__dict__["_lyapunov_value"])  # not computed by the run
    v = res.lyapunov
    assert not callable(res.__dict__["_lyapunov_value"]) and res.lyapunov is v  # computed once, then kept
    # an independent computation at a few samples: the controller's formula with M(q_k) from the model
    setup = sc.build(sc.settings({"t_final": 0.5}), "pac")
    ctrl, model = setup.controller, setup.model
    x = np.concatenate([res.phi_hat, res.states["delta_hat"] if "delta_hat" in res.states else res.delta_hat], axis=1)
    from adaptarm.simulation.simulator import parameters_in

    phi = parameters_in(ctrl.model, model)
    for k in (0, 123, len(res.t) - 1):
        want = ctrl.lyapunov(x[k], model.inertia(res.q[k]), res.e[k], res.r[k], phi, res.delta[k])
        assert v[k] == pytest.approx(want, rel=1e-12)
    assert res.to_pandas()["V"].to_numpy() == pytest.approx(v, rel=0, abs=0)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_equal_argument_structures_have_equal_numba_types():
    """The cheap key under which a compiled call skips ``numba.typeof``: two values with the same key have
    the same numba type, and the values below, which numba types differently, have different keys."""
    import numba

    from adaptarm.simulation.compiled import _structure
    from adaptarm.simulation.loop_data import Schedule

    a = np.zeros((3, 4))
    readonly = a.copy()
    readonly.setflags(write=False)
    values = [a, a[:, 1], a.T, readonly, np.zeros((3, 4), np.float32), np.zeros(4), 1.0, 2, True,
              (a, 1.0), (1.0, a), Schedule.of_period(1e-3, 1, 2), (np.zeros(3),), np.zeros((0, 2))]
    distinct = 0
    for i, u in enumerate(values):
        for w in values[i:]:
            if _structure(u) == _structure(w):  # (a key may differ where the types agree: only a compile check more)
                assert numba.typeof(u) == numba.typeof(w), (u, w)
            elif numba.typeof(u) != numba.typeof(w):
                distinct += 1
    assert distinct >= 60  # the draws do differ in type


def test_a_sweep_checks_each_point_once_for_all_its_controllers(monkeypatch):
    """check_all validates the settings of each (point, draw) once (they are the same for its controllers)
    and still builds every run; a bad point is refused naming its run."""
    from adaptarm.errors import ParameterError
    from adaptarm.sweeps import parse_spec
    from adaptarm.sweeps.spec import Expansion

    spec = parse_spec({"scenario": "thesis-ch4", "controllers": ["sac", "bac", "pac"], "settings": {"t_final": 0.01},
                       "grid": [{"key": "kn", "linspace": [0.5, 2.0, 4]}]})
    exp = Expansion(spec)
    calls = {"settings": 0, "build": 0}
    settings, build = type(exp.scenario).settings, type(exp.scenario).build

    def counting_settings(self, *a, **k):
        calls["settings"] += 1
        return settings(self, *a, **k)

    def counting_build(self, *a, **k):
        calls["build"] += 1
        return build(self, *a, **k)

    monkeypatch.setattr(type(exp.scenario), "settings", counting_settings)
    exp.check_all()
    assert calls["settings"] == 4  # 4 points, 3 controllers each
    monkeypatch.setattr(type(exp.scenario), "build", counting_build)
    exp.check_all()
    assert calls["build"] >= 12  # each run built (and check_settings' own builds)
    assert all(exp.checked(i) for i in range(exp.n_runs)) and not exp.checked(exp.n_runs)
    bad = Expansion(parse_spec({"scenario": "thesis-ch4", "controllers": ["sac", "pac"], "settings": {"t_final": 0.01},
                                "grid": [{"key": "kn", "values": [1.0, -1.0]}]}))
    with pytest.raises(ParameterError, match=r"run 2"):
        bad.check_all()
