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


# the skipped cycles of the gapped logs: ten gaps of 1 to 5 cycles (24 in all), as a paced run that
# woke late now and then leaves them
GAPS = {1000: 1, 2500: 3, 4000: 2, 5500: 5, 7000: 1, 8500: 4, 10000: 2, 11500: 3, 13000: 1, 14500: 2}


def exciting_pd_logs(folder):
    """Two 30 s `hw run --backend sim` logs of a PD-tracked exciting motion, ``folder / "even"`` and
    ``folder / "gaps"``: the same run, the second with the cycles of :data:`GAPS` skipped (the runner,
    unpaced, told to skip them: what a paced run does when it wakes late, without the wall clock)."""
    from adaptarm.hardware import SimBackend, build_setup, load_config, run

    (folder / "arm.toml").write_text(SIM_HW_CONFIG.format(
        controller="pd", duration=30.0, soft_start=1.0, settings="amplitude_deg = [40.0, 50.0]\nomega = 1.3",
        supervisor="speed_limit = 10.0"))
    cfg = load_config(folder / "arm.toml")
    for name, skip in (("even", None), ("gaps", GAPS)):
        setup = build_setup(cfg)
        outcome = run(cfg, SimBackend(setup), folder / name, setup=setup, paced=False, skip=skip)
        assert outcome.status == "completed" and outcome.timing["skipped"] == (sum(GAPS.values()) if skip else 0)
    return folder / "even", folder / "gaps"
