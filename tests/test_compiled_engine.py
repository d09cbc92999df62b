"""The compiled engine runs the same kernels as the Python engine: results agree to round-off."""

import numpy as np
import pytest

pytest.importorskip("numba")

from adaptarm.actuators import ConstantEffectiveness, StepFault  # noqa: E402
from adaptarm.errors import ParameterError, SimulationDiverged  # noqa: E402
from adaptarm.laws import BAC, PAC, PD, SAC, ComputedTorque  # noqa: E402
from adaptarm.simulation import SimulationOptions, simulate  # noqa: E402
from adaptarm.trajectories import CallableTrajectory, thesis_ch4_trajectory  # noqa: E402

from .conftest import CH4_BOUNDS, CH4_GAINS  # noqa: E402


def both(arm, ctrl, lam, **opts):
    out = []
    for engine in ("python", "compiled"):
        options = SimulationOptions(engine=engine, **opts)
        out.append(simulate(arm, ctrl, thesis_ch4_trajectory(), lam, [0.5, 0.5], options=options))
    return out


@pytest.mark.parametrize("make", [
    lambda arm: SAC(arm, **CH4_GAINS),
    lambda arm: BAC(arm, gamma_delta=25.0, **CH4_BOUNDS, **CH4_GAINS),
    lambda arm: PAC(arm, gamma_delta=25.0, update_sign="as_printed", **CH4_BOUNDS, **CH4_GAINS),
    lambda arm: BAC(arm, gamma_delta=2500.0, zeta=[0.1, 0.2, 0.3, 0.1], **CH4_BOUNDS, **CH4_GAINS),
    lambda arm: PD(arm, kp=15.0, kd=10.0),
])
def test_engines_agree_to_round_off(arm, make):
    ctrl = make(arm)
    fault = StepFault([-0.2, -0.2], [-0.75, -0.75], t_fault=0.7)
    py, nb = both(arm, ctrl, fault, t_final=1.5, rate_hz=500.0, substeps=2)
    assert nb.meta["engine"] == "compiled" and py.meta["engine"] == "python"
    for name in ("q", "dq", "tau", "tau_applied", "phi_hat", "delta_hat", "lyapunov"):
        if getattr(py, name) is None:  # PD has no Lyapunov function
            assert getattr(nb, name) is None
            continue
        np.testing.assert_allclose(getattr(nb, name), getattr(py, name), rtol=1e-11, atol=1e-11, err_msg=name)
    assert nb.bound_enforcements == py.bound_enforcements
    assert nb.meta["engine_reason"] is None and py.meta["engine_reason"] == "engine='python' requested"


def test_compiled_engine_reports_unsupported_combinations(arm):
    lam = ConstantEffectiveness([0.0, 0.0])
    with pytest.raises(ParameterError, match="ComputedTorque"):
        simulate(arm, ComputedTorque(arm, kp=1.0, kd=1.0), thesis_ch4_trajectory(), lam, [0, 0],
                 options=SimulationOptions(t_final=0.1, engine="compiled"))
    traj = CallableTrajectory(lambda t: [np.sin(t), 0.0])
    res = simulate(arm, SAC(arm, **CH4_GAINS), traj, lam, [0, 0], options=SimulationOptions(t_final=0.1, engine="auto"))
    assert res.meta["engine"] == "python"  # auto falls back


def test_compiled_divergence_names_signal(arm):
    ctrl = SAC(arm, kr=[500.0, 500.0], mu=1.5, kn=0.5, gamma_phi=0.55, rho=0.35)
    with pytest.raises(SimulationDiverged, match="dq|q"):
        simulate(arm, ctrl, thesis_ch4_trajectory(), ConstantEffectiveness([0.0, 0.0]), [0.5, 0.5],
                 options=SimulationOptions(t_final=2.0, rate_hz=20.0, state_bound=1e3, engine="compiled"))
