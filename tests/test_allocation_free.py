"""The compiled loop's allocation-free forms: borrowed arrays, and ``*_into`` kernels used only where they
match the pure kernel a component runs (a subclass that replaces a law never gets its parent's)."""

from __future__ import annotations

import numpy as np
import pytest

from adaptarm._kernel import HAVE_NUMBA, borrow, enable_numba, into_form_of
from adaptarm.actuators.chain import IdealActuation
from adaptarm.actuators.effectiveness import ConstantEffectiveness, StepFault
from adaptarm.laws import kernels as K
from adaptarm.laws.controllers import PAC
from adaptarm.scenarios import get_scenario
from adaptarm.simulation.binding import LoopComponents

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")


def _components(controller):
    sc = get_scenario("thesis-ch4")
    setup = sc.build(sc.settings({"t_final": 0.01}), "pac")
    return LoopComponents(setup.model, controller or setup.controller, setup.trajectory, IdealActuation(setup.effectiveness))


def _pac():
    sc = get_scenario("thesis-ch4")
    return sc.build(sc.settings({"t_final": 0.01}), "pac").controller


def sac_like_law(params, x, e, de, yd):
    """A law of its own (no into-form declared): SAC's, under another name."""
    return K.sac_law(params, x, e, de, yd)


class OwnLawPAC(PAC):
    """Replaces PAC's law: the loop must not pair it with PAC's allocation-free law."""

    law_kernel = staticmethod(sac_like_law)


class OwnUpdatePAC(PAC):
    advance_kernel = staticmethod(K.euler_advance)


def _rebuilt(cls, ctrl):
    other = cls.__new__(cls)
    other.__dict__.update(ctrl.__dict__)
    return other


def test_the_allocation_free_form_is_the_one_declared_for_the_very_kernel_a_component_runs():
    ctrl = _pac()
    k = _components(ctrl).kernels()
    assert k["controller_law_into"] is K.pac_law_into and k["controller_advance_into"] is K.pac_advance_into
    assert k["reference_into"] is not None and k["deliver_into"] is not None and k["effectiveness_delta_into"] is not None
    own_law = _components(_rebuilt(OwnLawPAC, ctrl)).kernels()
    assert own_law["controller_law"] is sac_like_law and own_law["controller_law_into"] is None  # its own law, by copy
    assert own_law["controller_advance_into"] is K.pac_advance_into  # the update it did not touch
    own_update = _components(_rebuilt(OwnUpdatePAC, ctrl)).kernels()
    assert own_update["controller_advance_into"] is K.euler_advance_into and own_update["controller_law_into"] is K.pac_law_into
    on_instance = _pac()
    on_instance.law_kernel = K.bac_law  # set on the instance: its own into-form, never PAC's
    assert _components(on_instance).kernels()["controller_law_into"] is K.bac_law_into
    assert into_form_of(sac_like_law) is None and into_form_of(None) is None


@pytest.mark.parametrize("eff", [ConstantEffectiveness([-0.3, 0.2]), StepFault([-0.1, 0.0], [-0.6, -0.5], 1.0)])
def test_effectiveness_into_equals_its_pure_kernel(eff):
    params = eff.kernel_parameters()
    for t in (0.0, 0.999, 1.0, 3.0):
        out = np.full(2, np.nan)
        into_form_of(eff.delta_kernel)(params, t, out)
        np.testing.assert_array_equal(out, eff.delta(t))


def test_borrow_is_the_identity_in_python_and_keeps_values_and_writes_when_compiled():
    import numba

    enable_numba()
    nested = (np.arange(3.0), (np.ones((2, 2)), 2.5))
    assert borrow(nested) is nested

    @numba.njit
    def through_borrowed(value, out):
        b = borrow(value)
        inner = borrow(out)
        for i in range(out.shape[0]):
            inner[i] = b[0][i] + b[1][0][0, 0] + b[1][1]  # written through a borrowed view of out
        return b[0].sum() + b[1][0].sum()

    out = np.zeros(3)
    assert through_borrowed(nested, out) == pytest.approx(3.0 + 4.0, abs=0)
    np.testing.assert_array_equal(out, np.arange(3.0) + 1.0 + 2.5)


def test_pwm_torque_into_equals_its_pure_kernel(rng):
    from adaptarm.scenarios import get_scenario as scenario

    sc = scenario("qarm-deficiency60")
    act = sc.build(sc.settings({}), "pac").effectiveness
    params = act.kernel_parameters()
    n = act.n_joints
    for _ in range(20):
        held, dq = rng.uniform(-1.2, 1.2, n), rng.uniform(-30.0, 30.0, n)  # past the current limit too
        out = np.full(n, np.nan)
        into_form_of(act.torque_kernel)(params, 0.0, np.ones(n), held, dq, out)
        np.testing.assert_allclose(out, act.torque_kernel(params, 0.0, np.ones(n), held, dq), rtol=1e-15, atol=0)


def test_an_into_form_that_allocates_is_refused_with_the_reason_and_auto_says_so():
    """The integrating half is compiled without reference counting when all its kernels have into-forms:
    one that allocates after all cannot be compiled so; the compiled engine refuses it, naming the
    contract, and ``engine="auto"`` runs the Python engine and says why (never silently)."""
    import warnings

    from adaptarm.simulation import SimulationOptions, simulate
    from adaptarm.simulation.compiled import NotCompilable, run_compiled

    from . import support_components as user

    sc = get_scenario("thesis-ch4")
    setup = sc.build(sc.settings({"t_final": 0.01}), "pac")
    eff = user.AllocatingInto(-0.5)
    parts = LoopComponents(setup.model, setup.controller, setup.trajectory, IdealActuation(eff))
    opts = SimulationOptions(t_final=0.01, rate_hz=1000.0)
    with pytest.raises(NotCompilable, match="must not allocate"):
        run_compiled(parts, np.asarray(setup.q0, float), np.asarray(setup.dq0, float), opts)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        res = simulate(setup.model, setup.controller, setup.trajectory, eff, setup.q0, setup.dq0,
                       opts.model_copy(update={"engine": "auto"}))
    assert res.meta["engine"] == "python" and "must not allocate" in res.meta["engine_reason"]


def test_the_scalar_log_odds_estimate_equals_the_array_form_bit_for_bit(rng):
    lower, upper = np.array([-0.77, -0.5]), np.array([-0.5, 0.3])
    for l in (rng.normal(0.0, 5.0, (50, 2)), np.array([[0.0, -0.0], [40.0, -40.0], [800.0, -800.0]])):
        want = K.bounded_from_log_odds(l, lower, upper)
        got = np.array([[K.bounded_from_log_odds_entry(float(v), float(lower[j]), float(upper[j]))
                         for j, v in enumerate(row)] for row in l])
        np.testing.assert_array_equal(got, want)


def test_pwm_sample_equals_an_independent_numpy_chain_with_every_stage_acting(rng):
    """The PWM chain's sample (its into-form, which the pure kernel calls) against the chain written with
    numpy's ``clip``: (2.10), the saturation and the rate limiter, each acting somewhere in the draws,
    and a NaN torque flagged by both clipping stages; in Python and compiled."""
    import numba

    from adaptarm.actuators.chain import pwm_sample, pwm_sample_into

    sc = get_scenario("qarm-deficiency60")
    act = sc.build(sc.settings({}), "pac").effectiveness
    params, n, h = act.kernel_parameters(), act.n_joints, 0.002
    conv = params.conversion
    enable_numba()
    compiled_into = numba.njit(lambda *a: pwm_sample_into(*a))
    acted = np.zeros(2)
    for k in range(60):
        lam, tau, prev = rng.uniform(0.2, 1.2, n), rng.uniform(-60.0, 60.0, n), rng.uniform(-0.5, 0.5, n)
        if k == 0:
            tau[0] = np.nan
        lam_tau = lam * tau
        duty = conv.scale * lam_tau * conv.resistance / (conv.servos * conv.kt * conv.supply)
        sat = np.clip(duty, -params.pwm_limit, params.pwm_limit)
        step = params.pwm_rate * h
        held = np.clip(sat, prev - step, prev + step)
        held[np.isnan(sat)] = np.nan
        want_flags = np.array([~(sat == duty), ~(held == sat)], dtype=float)
        got = pwm_sample(params, prev, 0.0, lam, tau, h)
        np.testing.assert_array_equal(got[0], held)
        np.testing.assert_array_equal(got[1], held)
        np.testing.assert_array_equal(got[2], np.array([lam_tau, duty, sat]))
        np.testing.assert_array_equal(got[3], want_flags)
        out = (np.empty(n), np.empty(n), np.empty((3, n)), np.empty((2, n)))
        compiled_into(params, prev, 0.0, lam, tau, h, *out)
        for a, b in zip(out, got, strict=True):
            np.testing.assert_array_equal(a, b)
        acted += want_flags.sum(axis=1)
    assert np.all(acted > 0), acted  # the draws exercised both clipping stages


def test_the_qarm_loop_samples_without_reference_counts():
    """QArm PAC through the PWM chain: every kernel of the sampling half has an allocation-free form (the
    generated regressor in the hardware's angles, the chain's sample), so the engine compiles that half
    without reference counting; a PWM kind without a sample into-form keeps the counted path."""
    from adaptarm.simulation.compiled import loop_module

    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings({"t_final": 0.01}), "pac")
    parts = LoopComponents(setup.model, setup.controller, setup.trajectory, setup.effectiveness)
    module, _ = loop_module(parts)
    assert module.SAMPLE_WITHOUT_REFCOUNTS and module.PLANT_WITHOUT_REFCOUNTS
    assert into_form_of(setup.effectiveness.sample_kernel) is not None
