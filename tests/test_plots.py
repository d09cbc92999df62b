"""Figures: the chapter 5 case figure and the ``estimates``/``torque`` kinds of ``result.plot``."""

import numpy as np
import pytest

from adaptarm.analysis.plots import parameter_groups
from adaptarm.errors import ParameterError
from adaptarm.models import two_link_imi
from adaptarm.models.base import KernelModel
from adaptarm.models.qarm import qarm, qarm_shoulder_elbow
from adaptarm.reports.ch5 import plot_case
from adaptarm.scenarios import get_scenario

SHORT = {"t_final": 1.0, "engine": "python"}


def _run(name, controller):
    scenario = get_scenario(name)
    return scenario.run(scenario.settings(dict(SHORT)), controller)


@pytest.fixture(scope="module")
def qarm_runs():
    return {c: _run("qarm-deficiency60", c) for c in ("sac", "pac")}


@pytest.fixture(scope="module")
def ch4_runs():
    return {c: _run("thesis-ch4", c) for c in ("sac", "bac")}


def _axes_by_ylabel(fig, text):
    return [ax for ax in fig.axes if text in ax.get_ylabel()]


def _legend_labels(ax):
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def test_model_parameter_units():
    assert two_link_imi().parameter_unit_dict() == {
        "p1": "kg m^2", "p2": "kg m^2", "p3": "kg m^2", "fd1": "N m s", "fd2": "N m s"}
    for model in (qarm_shoulder_elbow(), qarm()):
        units = model.parameter_unit_dict()
        assert set(units) == set(model.parameter_names)
        assert all(units[k] == ("kg" if k.startswith("m") else "kg m^2") for k in units)
    arm = two_link_imi()
    assert arm.with_theta(p2=0.196).parameter_units == arm.parameter_units  # copies keep their units
    with pytest.raises(ParameterError, match="parameter_units"):
        KernelModel(name="x", n_joints=2, theta_names=arm.theta_names, theta=arm.theta,
                    parameter_names=arm.parameter_names, kernels=arm.kernels, parameter_units=("kg",))


def test_case_figure_has_no_delta_panel_for_sac(qarm_runs):
    assert not _axes_by_ylabel(plot_case(qarm_runs["sac"], "sac"), r"\hat\delta")
    assert len(_axes_by_ylabel(plot_case(qarm_runs["pac"], "pac"), r"\hat\delta")) == 1


def test_case_figure_angle_legend_has_the_desired_trajectories(qarm_runs):
    res = qarm_runs["sac"]
    (ax,) = _axes_by_ylabel(plot_case(res, "sac"), "joint angle")
    labels = _legend_labels(ax)
    assert "shoulder desired" in labels and "elbow desired" in labels
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["elbow desired"].get_ydata(), np.degrees(res.qd[:, 1]))


def test_case_figure_parameter_axes_carry_units(qarm_runs):
    res = qarm_runs["pac"]
    fig = plot_case(res, "pac")
    (kg,) = _axes_by_ylabel(fig, "[kg]")
    (kgm2,) = _axes_by_ylabel(fig, "[kg m$^2$]")
    units = dict(zip(res.parameter_names, res.meta["parameter_units"], strict=True))
    for ax, unit in ((kg, "kg"), (kgm2, "kg m^2")):
        names = {label.split()[-1] for label in _legend_labels(ax)}
        assert names == {k for k, u in units.items() if u == unit}


def test_case_figure_torque_panels_show_command_delivery_and_duty(qarm_runs):
    res = qarm_runs["pac"]
    assert res.duty is not None
    fig = plot_case(res, "pac")
    for j, joint in enumerate(("shoulder", "elbow")):
        (ax,) = _axes_by_ylabel(fig, f"{joint} torque")
        lines = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
        np.testing.assert_array_equal(lines[r"commanded $\tau$"], res.tau[:, j])
        np.testing.assert_array_equal(lines["delivered (motor)"], res.tau_applied[:, j])
        # the duty lives on a twin axis sharing this panel's x-axis
        twins = [a for a in ax.get_shared_x_axes().get_siblings(ax) if a is not ax and "PWM duty" in a.get_ylabel()
                 and a.get_position().bounds == ax.get_position().bounds]
        assert len(twins) == 1
        duty = {ln.get_label(): ln.get_ydata() for ln in twins[0].get_lines()}
        np.testing.assert_array_equal(duty["PWM duty (right)"], res.duty[:, j])
        assert len(_legend_labels(ax)) == 3


def test_estimates_kind_units_and_no_delta_for_sac(ch4_runs):
    sac = ch4_runs["sac"].plot("estimates")
    assert not _axes_by_ylabel(sac, r"\hat\delta")
    assert len(_axes_by_ylabel(sac, "[kg m$^2$]")) == 1 and len(_axes_by_ylabel(sac, "[N m s]")) == 1
    bac = ch4_runs["bac"].plot("estimates")
    assert len(_axes_by_ylabel(bac, r"\hat\delta")) == 1 and len(bac.axes) == 3


def test_torque_kind_with_ideal_actuator_has_no_duty(ch4_runs):
    res = ch4_runs["bac"]
    assert res.duty is None
    fig = res.plot("torque")
    assert not _axes_by_ylabel(fig, "PWM duty") and len(fig.axes) == res.n_joints
    for j, ax in enumerate(fig.axes):
        lines = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
        np.testing.assert_array_equal(lines[r"delivered $\Lambda\tau$"], res.tau_applied[:, j])


def test_unknown_units_give_one_unlabelled_group(ch4_runs):
    res = ch4_runs["sac"]
    meta = dict(res.meta, parameter_units=[])
    res_unknown = res.truncate(res.t[-1])
    res_unknown.meta = meta
    assert parameter_groups(res_unknown) == [("", list(range(res.phi_hat.shape[1])))]
    assert [ax.get_ylabel() for ax in res_unknown.plot("estimates").axes][0].startswith(r"$\hat\phi$" + "\n")
