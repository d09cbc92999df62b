import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adaptarm.errors import ParameterError
from adaptarm.trajectories import CallableTrajectory, SmoothSine, thesis_ch4_trajectory


def central(traj, t, h=1e-5):
    qp, dqp, _ = traj.evaluate(t + h)
    qm, dqm, _ = traj.evaluate(t - h)
    return (qp - qm) / (2 * h), (dqp - dqm) / (2 * h)


@settings(max_examples=60, deadline=None)
@given(
    a=st.floats(0.05, 2.0), w=st.floats(0.1, 5.0), c=st.floats(0.05, 3.0), off=st.floats(-1, 1), t=st.floats(0.01, 20.0)
)
def test_smooth_sine_derivatives_match_finite_differences(a, w, c, off, t):
    traj = SmoothSine(amplitude=[a, -a], omega=w, c=c, offset=off)
    _, dq, ddq = traj.evaluate(t)
    fd_dq, fd_ddq = central(traj, t)
    scale = a * (1 + w) ** 2 * (1 + c) ** 2
    np.testing.assert_allclose(dq, fd_dq, atol=1e-6 * scale)
    np.testing.assert_allclose(ddq, fd_ddq, atol=1e-5 * scale)


def test_thesis_trajectory_values():
    traj = thesis_ch4_trajectory()
    q, dq, ddq = traj.evaluate(0.0)
    assert np.all(q == 0) and np.all(dq == 0) and np.all(ddq == 0)  # smooth start
    q, _, _ = traj.evaluate(2.0)
    expected = np.array([0.7, 1.2]) * np.sin(2.0) * (1 - np.exp(-0.3 * 8.0))
    np.testing.assert_allclose(q, expected, rtol=1e-15)


def test_callable_trajectory_exact_and_fallback():
    exact = CallableTrajectory(lambda t: [np.sin(t), t**2], lambda t: [np.cos(t), 2 * t], lambda t: [-np.sin(t), 2.0])
    approx = CallableTrajectory(lambda t: [np.sin(t), t**2])
    for t in (0.3, 1.7, 4.0):
        for a, b in zip(exact.evaluate(t), approx.evaluate(t), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_trajectory_validation():
    with pytest.raises(ParameterError, match="c"):
        SmoothSine(amplitude=[1.0], omega=1.0, c=0.0)
    with pytest.raises(ParameterError, match="omega"):
        SmoothSine(amplitude=[1.0, 1.0], omega=[1.0, 2.0, 3.0], c=1.0)
    with pytest.raises(ParameterError, match="position"):
        CallableTrajectory("not callable")  # type: ignore[arg-type]
