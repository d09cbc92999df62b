"""Logs for the tests of identification and validation: runs of the sim backend."""

from __future__ import annotations


SIM_HW_CONFIG = """
scenario = "qarm-deficiency60"
controller = "{controller}"
duration = {duration}
soft_start = {soft_start}
[settings]
rate_hz = 500.0
{settings}
[supervisor]
joint_lower_deg = [-85.0, -95.0]
joint_upper_deg = [85.0, 75.0]
pwm_cap = 0.4
{supervisor}
[sim]
paced = false
"""


def sim_hw_log(folder, controller: str, *, duration: float = 3.0, soft_start: float = 0.5, settings: str = "",
               supervisor: str = ""):
    """A `hw run --backend sim` log of qarm-deficiency60 in ``folder / "log"`` (the CLI, exit 0)."""
    from adaptarm.cli import main

    (folder / "arm.toml").write_text(SIM_HW_CONFIG.format(controller=controller, duration=duration,
                                                          soft_start=soft_start, settings=settings,
                                                          supervisor=supervisor))
    assert main(["hw", "run", str(folder / "arm.toml"), "--backend", "sim", "--out", str(folder / "log")]) == 0
    return folder / "log"
