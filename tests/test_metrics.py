"""Metrics against closed-form integrals."""

import numpy as np
import pytest

from adaptarm.analysis.metrics import compute_metrics, held_integral
from adaptarm.simulation import SimulationResult


def synthetic(mode: str, t_end: float = 10.0, n: int = 20001) -> SimulationResult:
    t = np.linspace(0.0, t_end, n)
    e = np.stack([np.sin(t), 0.5 * np.cos(t)], axis=1)
    zeros = np.zeros_like(e)
    tau = np.stack([np.full_like(t, 2.0), t], axis=1)
    return SimulationResult(
        t=t, q=-e, dq=zeros, qd=zeros, dqd=zeros, e=e, r=zeros, tau=tau, tau_applied=0.5 * tau, delta=zeros - 0.5,
        phi_hat=np.zeros((n, 0)), delta_hat=zeros, bound_hits=zeros, meta={"mode": mode},
    )


def test_integrals_match_closed_forms():
    T = 10.0
    m = compute_metrics(synthetic("continuous", T))
    assert m.ise[0] == pytest.approx(T / 2 - np.sin(2 * T) / 4, rel=1e-7)
    assert m.ise[1] == pytest.approx(0.25 * (T / 2 + np.sin(2 * T) / 4), rel=1e-7)
    assert m.ist[0] == pytest.approx(4.0 * T, rel=1e-12)
    assert m.ist[1] == pytest.approx(T**3 / 3, rel=1e-7)
    assert m.ist_applied[0] == pytest.approx(T, rel=1e-12)
    assert m.max_error_deg[0] == pytest.approx(np.degrees(1.0), rel=1e-6)  # max |sin t| = 1 rad
    assert m.rms_error_deg[0] == pytest.approx(np.degrees(np.sqrt(m.ise[0] / T)), rel=1e-12)


def test_held_integral_is_exact_for_zero_order_hold():
    t = np.array([0.0, 0.5, 1.5, 2.0])
    v = np.array([[1.0], [2.0], [3.0], [100.0]])  # the last sample is never held
    assert held_integral(t, v)[0] == pytest.approx(0.5 * 1 + 1.0 * 2 + 0.5 * 3)
    m = compute_metrics(synthetic("sampled", 10.0, 10001))
    assert m.ist[1] == pytest.approx(sum(tk**2 for tk in np.linspace(0, 10, 10001)[:-1]) * 1e-3, rel=1e-12)


def test_average_error_definition():
    # ||e|| = sqrt(sin^2 + cos^2 / 4); its mean over whole periods equals the elliptic mean
    m = compute_metrics(synthetic("continuous", 2 * np.pi * 5, 200001))
    tt = np.linspace(0, 2 * np.pi, 400001)
    expected = np.degrees(np.mean(np.sqrt(np.sin(tt) ** 2 + 0.25 * np.cos(tt) ** 2)))
    assert m.average_error_deg == pytest.approx(expected, rel=1e-6)
