"""The supervised real-time runner against the simulated arm: it reproduces the offline simulation,
every supervisor rule trips on an injected fault with zero PWM in the same cycle, signals stop it
cleanly, and the log is written in chunks and loads as a result.

Paced runs go on a simulated clock (tests/support_clock.py): a stall is the fake clock moved on, a
signal is sent at a given simulated time, so the cycles that are late, skipped or interrupted are
the same on any machine, however busy."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from adaptarm.cli import main
from adaptarm.errors import ParameterError
from adaptarm.hardware import (
    BackendError,
    Reading,
    SimBackend,
    build_setup,
    load_log,
    parse_config,
    run,
)
from adaptarm.hardware.log import read_log_table
from adaptarm.scenarios import get_scenario

from .support_clock import FakeClock

BASE = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 2.0, "soft_start": 0.0, "log_chunk": 100}


def config(**changes):
    return parse_config({**BASE, **changes})


def test_unpaced_sim_run_reproduces_the_offline_simulation(tmp_path):
    cfg = config(duration=10.0, settings={"t_final": 10.0})
    out = run(cfg, SimBackend(build_setup(cfg)), tmp_path, paced=False)
    assert out.status == "completed" and out.trip is None and out.samples == 5001
    log = load_log(tmp_path)
    sc = get_scenario("qarm-deficiency60")
    offline = sc.run(sc.settings({"t_final": 10.0, "engine": "python"}), "pac")
    for name in ("q", "dq", "tau", "duty", "delta_hat", "phi_hat"):
        np.testing.assert_allclose(getattr(log, name), getattr(offline, name), rtol=1e-9, atol=1e-12, err_msg=name)
    for name in ("duty_command", "duty_saturated"):
        np.testing.assert_allclose(log.stage_outputs[name], offline.stage_outputs[name], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(log.stage_flags["saturation"], offline.stage_flags["saturation"])
    assert log.metrics.ise == pytest.approx(offline.metrics.ise, rel=1e-9)
    # the delivered torque the currents imply: the held duty of the previous sample at this sample's speed
    servos = np.asarray(SimBackend(build_setup(cfg)).act.motor.servos)
    motor = SimBackend(build_setup(cfg)).act.motor
    implied = servos * motor.kt * (offline.duty[:-1] * motor.supply - motor.effective_ke * offline.dq[1:]) / motor.resistance
    np.testing.assert_allclose(log.tau_applied[1:], implied, rtol=1e-9, atol=1e-9)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "completed" and info["samples"] == 5001 and info["config"]["controller"] == "pac"


class Faulty(SimBackend):
    """The simulated arm with a fault injected from ``at`` seconds on; a ``slow`` read takes three
    periods of ``clock`` (a FakeClock)."""

    def __init__(self, setup, fault, at=0.3, clock=None):
        super().__init__(setup)
        self.fault, self.at, self.clock = fault, at, clock

    def read(self):
        r = super().read()
        t = (self.k - 1) * self.h
        if t >= self.at:
            if self.fault == "nan":
                r.q[1] = np.nan
            elif self.fault == "frozen":  # a stale read-out: the whole reading repeats
                self._frozen = getattr(self, "_frozen", r)
                r = Reading(**{k: np.copy(v) for k, v in vars(self._frozen).items()})
            elif self.fault == "no_reply":
                raise BackendError("no status packet from servo 2 within 10 ms")
            elif self.fault == "error_bit":
                r.error_bits[0] = 32.0  # overload
            elif self.fault == "hot":
                r.temperature[1] = 81.0
            elif self.fault == "slow":
                self.clock.advance(3 * self.h)
        return r


class Stalling(SimBackend):
    """The simulated arm whose read stalls once, at ``at`` seconds, for ``stall`` seconds of ``clock``."""

    def __init__(self, setup, clock, at=0.3, stall=0.0125):
        super().__init__(setup)
        self.clock, self.at, self.stall, self.told = clock, at, stall, []

    def skipped(self, cycles):
        self.told.append((self.k, cycles))
        super().skipped(cycles)

    def read(self):
        r = super().read()
        if abs((self.k - 1) * self.h - self.at) < 1e-9:
            self.clock.advance(self.stall)
        return r


def _paced(cfg, backend, out, clock, **kw):
    """A paced run on the simulated clock."""
    return run(cfg, backend, out, clock=clock, sleep=clock.sleep, **kw)


def test_a_stall_skips_the_missed_cycles_and_keeps_plant_reference_and_log_on_the_wall_clock(tmp_path):
    cfg = config(duration=1.0, supervisor={"max_missed_in_row": None})
    clock = FakeClock()
    backend = Stalling(build_setup(cfg), clock)
    out = _paced(cfg, backend, tmp_path, clock)
    assert out.status == "completed_late", out.trip  # 6 of 501 deadlines missed: above 1 %
    h = backend.h
    log = load_log(tmp_path)
    k = np.rint(log.t / h).astype(int)
    np.testing.assert_allclose(log.t, k * h, atol=1e-12)
    # a 12.5 ms stall in cycle 150's read (0.3 s) at 500 Hz: that cycle is late, the five cycles whose
    # deadlines passed meanwhile are skipped, and the log's time jumps over them to cycle 156 (0.312 s)
    assert (out.timing["missed"], out.timing["skipped"]) == (6, 5), out.timing
    assert np.flatnonzero(np.diff(k) > 1).tolist() == [150] and k[151] == 156
    assert len(log.t) + out.timing["skipped"] == int(round(cfg.duration / h)) + 1 == k[-1] + 1
    assert backend.told == [(151, 5)]  # told once, after cycle 150's read: five periods pass for the plant
    # the simulated plant was advanced over the skipped periods: its time is the loop's at the end
    assert (backend.k - 1) == k[-1]


def test_skipped_periods_pass_for_the_sim_backends_sensor_too():
    """After skipped cycles a velocity by difference spans one period, not the gap (else it reads
    the gap's travel as speed)."""
    cfg = config(settings={"velocity": "difference", "fidelity": "sensing"})
    backend = SimBackend(build_setup(cfg), engine="python")
    backend.open()
    n = backend.n_joints
    for _ in range(200):
        backend.read()
        backend.write(np.array([0.3, -0.3]))
    backend.skipped(9)
    reading = backend.read()
    true = backend.z[n:]
    assert np.all(np.abs(reading.dq - true) < 0.2 * np.abs(true) + 0.05), (reading.dq, true)


def test_a_stall_longer_than_the_missed_deadline_limit_trips_the_supervisor(tmp_path):
    """Cycle 150 late, the next five skipped: six in a row, above 4, tripped in the cycle after the gap."""
    cfg = config(duration=1.0, supervisor={"max_missed_in_row": 4})
    clock = FakeClock()
    out = _paced(cfg, Stalling(build_setup(cfg), clock), tmp_path, clock)
    assert out.status == "tripped" and out.trip.rule == "missed_deadlines" and out.trip.value == 6, out.trip
    assert out.trip.time == pytest.approx(0.312, abs=1e-9)
    assert load_log(tmp_path).t[-1] == pytest.approx(0.312, abs=1e-9)  # the cycle that tripped it, logged


@pytest.mark.parametrize(("fault", "rule", "paced"), [
    ("nan", "non_finite_reading", False), ("frozen", "frozen_reading", False), ("no_reply", "communication", False),
    ("error_bit", "hardware_error", False), ("hot", "temperature", False), ("slow", "missed_deadlines", True),
])
def test_each_supervisor_rule_trips_with_zero_pwm_and_a_loadable_log(tmp_path, fault, rule, paced):
    cfg = config(supervisor={"frozen_cycles": 20, "max_missed_in_row": 3})
    clock = FakeClock()
    backend = Faulty(build_setup(cfg), fault, clock=clock)
    out = run(cfg, backend, tmp_path, paced=paced, clock=clock, sleep=clock.sleep)
    assert out.status == "tripped" and out.trip.rule == rule, out.trip
    # a read-out frozen at 0.3 s's reading trips when it has come 20 more times; slow reads of 3
    # periods: cycle 150 late, 151 and 152 skipped (3 in a row), the trip in cycle 153; the others at
    # once, in cycle 150
    when = {"frozen": 0.3 + 20 * 0.002, "slow": 0.306}.get(fault, 0.3)
    assert out.trip.time == pytest.approx(when, abs=1e-9), out.trip
    assert np.all(backend.writes[-1] == 0.0) and not backend.torque_on and not backend.is_open
    assert backend.stops == 1
    info, table = read_log_table(tmp_path)
    assert info["status"] == "tripped" and info["trip"]["rule"] == rule and table.num_rows == info["samples"]
    log = load_log(tmp_path)
    assert log.t[-1] < 0.3 + 3 * 20 * 0.002 + 1e-9 and np.all(np.isfinite(log.q[:-1]))
    ok = table.column("supervisor_ok").to_numpy()
    if rule in ("missed_deadlines", "communication"):  # tripped after the write, or no reading to log
        assert np.all(ok == 1.0)
    else:  # the last row is the reading that tripped it, with the zero PWM that went out
        assert np.all(ok[:-1] == 1.0) and ok[-1] == 0.0 and np.all(log.duty[-1] == 0.0)


def test_position_limit_and_pwm_cap_trip_in_the_same_cycle(tmp_path):
    cfg = config(settings={"amplitude_deg": [30.0, 45.0]}, supervisor={"joint_upper_deg": [85.0, 75.0]})
    setup = build_setup(cfg)
    tight = config(settings={"amplitude_deg": [30.0, 45.0]},
                   supervisor={"joint_lower_deg": [-85.0, -95.0], "joint_upper_deg": [85.0, 75.0], "pwm_cap": 0.05})
    backend = SimBackend(setup)
    out = run(tight, backend, tmp_path / "cap", setup=setup, paced=False)
    assert out.trip.rule == "pwm_cap" and abs(out.trip.value) > 0.05
    assert np.all(backend.writes[-2] == 0.0)  # the zero went out in the tripping cycle, before the stop
    assert np.all(np.abs(np.array(backend.writes[:-2])) <= 0.05 + 1e-12)  # nothing above the cap was ever written
    backend = Faulty(setup, "none")
    backend.read_orig = backend.read

    def drifting():
        r = backend.read_orig()
        r.q[0] += np.radians(100.0) * max(0.0, (backend.k - 1) * backend.h - 0.2)
        return r

    backend.read = drifting
    out = run(cfg, backend, tmp_path / "limit", setup=setup, paced=False)
    assert out.trip.rule == "position_limit" and out.trip.joint == 1 and out.trip.value > 83.0


def test_preflight_refuses_a_trajectory_beyond_the_limits_and_bad_gains(tmp_path, capsys):
    with pytest.raises(ParameterError, match="trajectory: joint 2 reaches"):
        run(config(duration=20.0, settings={"amplitude_deg": [10.0, 80.0]}), SimBackend(build_setup(config())), None,
            paced=False)
    cfg_file = tmp_path / "bad.toml"
    cfg_file.write_text('scenario = "qarm-deficiency60"\ncontroller = "pac"\n[settings]\nkr = [0.01, 0.01]\nmu = 0.01\n')
    assert main(["hw", "check", str(cfg_file)]) == 2
    assert "gain condition (3.37) violated" in capsys.readouterr().err
    cfg_file.write_text('scenario = "qarm-deficiency60"\ncolour = "red"\n')
    assert main(["hw", "check", str(cfg_file)]) == 2
    assert "colour: unknown key" in capsys.readouterr().err
    cfg_file.write_text('scenario = "qarm-deficiency60"\n[settings]\nfidelity = "ideal"\n')
    assert main(["hw", "check", str(cfg_file)]) == 2
    assert "settings.fidelity" in capsys.readouterr().err


def test_soft_start_begins_at_the_measured_pose(tmp_path):
    cfg = config(soft_start=1.0, settings={"q0_deg": [10.0, -20.0]})
    run(cfg, SimBackend(build_setup(cfg)), tmp_path, paced=False)
    log = load_log(tmp_path)
    np.testing.assert_allclose(log.qd[0], np.radians([10.0, -20.0]), atol=1e-12)
    np.testing.assert_allclose(log.dqd[0], 0.0, atol=1e-12)
    sc = get_scenario("qarm-deficiency60")
    setup = sc.build(sc.settings({"q0_deg": [10.0, -20.0]}), "pac")
    after = log.t >= 1.0
    np.testing.assert_allclose(log.qd[after], setup.trajectory.evaluate_many(log.t[after])[0], atol=1e-12)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_at_a_given_time_stops_the_run_in_that_cycle(tmp_path, capsys, monkeypatch, sig):
    """``hw run`` on the simulated clock, the signal sent to this process at 0.5 s of it: the cycle at
    0.5 s completes, the run stops before the next one, exit 130, and the log holds its 251 samples."""
    import adaptarm.hardware as hardware

    clock = FakeClock()
    clock.signal_at(0.5, sig)
    real_run = hardware.run
    monkeypatch.setattr(hardware, "run", lambda *a, **k: real_run(*a, clock=clock, sleep=clock.sleep, **k))
    (tmp_path / "run.toml").write_text('scenario = "qarm-deficiency60"\ncontroller = "pac"\nduration = 60.0\n'
                                       'soft_start = 0.0\nlog_chunk = 50\n')
    out = tmp_path / "log"
    assert main(["hw", "run", str(tmp_path / "run.toml"), "--out", str(out), "--json"]) == 130
    assert clock.fired == [0.5]
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "interrupted" and summary["trip"]["rule"] == "interrupted"
    assert summary["trip"]["detail"] == f"{sig.name} received" and summary["trip"]["time"] == pytest.approx(0.5, abs=1e-9)
    assert summary["timing"]["missed"] == 0
    info, table = read_log_table(out)
    assert info["status"] == "interrupted" and table.num_rows == info["samples"] == summary["samples"] == 251
    assert load_log(out).t[-1] == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_from_another_process_stop_the_arm_and_keep_a_complete_log(tmp_path, sig):
    """The command line's own process, signalled from outside while it runs: unpaced, and an hour long,
    so that it is still running when the signal comes whatever the machine's load."""
    cfg_file = tmp_path / "run.toml"
    # the Python engine: nothing to compile in the child, so the signal reaches a running loop
    cfg_file.write_text('scenario = "qarm-deficiency60"\ncontroller = "pac"\nduration = 3600.0\nlog_chunk = 50\n'
                        'engine = "python"\n[sim]\npaced = false\n')
    out = tmp_path / "log"
    proc = subprocess.Popen([sys.executable, "-m", "adaptarm", "hw", "run", str(cfg_file), "--out", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300  # a wait for the log to grow, not a bound on how fast
    while time.monotonic() < deadline and proc.poll() is None and not (
            (out / "log.arrow").exists() and (out / "log.arrow").stat().st_size > 20_000):
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    summary = json.loads(stdout)
    assert summary["status"] == "interrupted" and summary["trip"]["rule"] == "interrupted"
    assert summary["trip"]["detail"] == f"{sig.name} received"
    info, table = read_log_table(out)
    assert info["status"] == "interrupted" and table.num_rows == info["samples"] > 0
    assert load_log(out).t.shape[0] == info["samples"]


def test_a_log_cut_mid_chunk_loads_up_to_its_last_complete_chunk(tmp_path):
    cfg = config(duration=1.0)
    run(cfg, SimBackend(build_setup(cfg)), tmp_path, paced=False)
    full = load_log(tmp_path)
    data = (tmp_path / "log.arrow").read_bytes()
    (tmp_path / "log.arrow").write_bytes(data[: int(len(data) * 0.7)])
    info, table = read_log_table(tmp_path)
    assert info.get("truncated") and 0 < table.num_rows < full.t.shape[0] and table.num_rows % 100 == 0
    np.testing.assert_array_equal(load_log(tmp_path).q, full.q[: table.num_rows])


def test_unknown_backends_and_missing_sdks_are_clear_errors(tmp_path, capsys):
    cfg_file = tmp_path / "run.toml"
    cfg_file.write_text('scenario = "qarm-deficiency60"\n')
    assert main(["hw", "run", str(cfg_file), "--backend", "lego", "--out", str(tmp_path / "o")]) == 2
    assert "--backend" in capsys.readouterr().err
    assert os.path.exists(cfg_file)


def test_preflight_checks_the_duration_that_runs_and_limits_must_be_finite():
    cfg = config(duration=2.0, settings={"amplitude_deg": [10.0, 80.0]})  # fine for 2 s, not for 20 s
    with pytest.raises(ParameterError, match="trajectory: joint 2 reaches"):
        run(cfg, SimBackend(build_setup(cfg)), None, paced=False, duration=20.0)
    with pytest.raises(ParameterError, match="finite"):
        config(supervisor={"joint_upper_deg": [float("nan"), 75.0]})
    with pytest.raises(ParameterError, match="gear"):
        config(dynamixel={"gear": [1.0, float("inf")]})


# -- late cycles on the simulated clock -----------------------------------------------------------

class LateArm(SimBackend):
    """The simulated arm whose read of cycle ``k`` takes ``stalls[k]`` seconds of the fake clock."""

    def __init__(self, setup, clock, stalls):
        super().__init__(setup)
        self.clock, self.stalls = clock, stalls

    def read(self):
        r = super().read()
        self.clock.advance(self.stalls.get(self.k - 1, 0.0))
        return r


def _late_run(tmp_path, stalls, **supervisor):
    cfg = config(supervisor={"max_missed_in_row": None, **supervisor})
    clock = FakeClock()
    setup = build_setup(cfg)
    return run(cfg, LateArm(setup, clock, stalls), tmp_path, setup=setup, clock=clock, sleep=clock.sleep)


LATE = {100 + 20 * i: 1.2 * 0.002 for i in range(15)}  # 15 cycles of 1001 whose command goes out late


@pytest.mark.parametrize(("limit", "status"), [(None, "completed"), (0.02, "completed"), (0.01, "completed_late"),
                                               ("default", "completed_late")])
def test_a_run_that_misses_more_deadlines_than_allowed_completes_late(tmp_path, limit, status):
    """1.5 % of the deadlines missed: above the default limit (1 %), so the run is completed_late."""
    out = _late_run(tmp_path, LATE, **({} if limit == "default" else {"max_missed_fraction": limit}))
    assert out.status == status
    assert out.timing["missed"] == 15 and out.timing["skipped"] == 0
    assert out.timing["missed_fraction"] == pytest.approx(15 / 1001)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == status and info["max_missed_fraction"] == (0.01 if limit == "default" else limit)
    assert load_log(tmp_path).t.shape == (1001,)


def test_a_stall_past_the_next_deadline_skips_cycles_on_a_fake_clock(tmp_path):
    """A read 4.5 periods long at cycle 300: that cycle is late and the next 3 are skipped, deterministically."""
    out = _late_run(tmp_path, {300: 4.5 * 0.002})
    assert out.status == "completed" and (out.timing["missed"], out.timing["skipped"]) == (4, 3)
    k = np.rint(load_log(tmp_path).t / 0.002).astype(int)
    assert k.shape == (998,) and np.flatnonzero(np.diff(k) > 1).tolist() == [300] and k[301] == 304


def test_hw_run_exits_4_and_warns_when_it_completes_late(tmp_path, capsys, monkeypatch):
    import adaptarm.hardware as hardware
    import adaptarm.hardware.runner as runner

    clock = FakeClock()
    real_run = hardware.run
    monkeypatch.setattr(runner, "make_backend", lambda name, cfg, setup, port=None: LateArm(setup, clock, LATE))
    monkeypatch.setattr(hardware, "run", lambda *a, **k: real_run(*a, clock=clock, sleep=clock.sleep, **k))
    (tmp_path / "arm.toml").write_text('scenario = "qarm-deficiency60"\ncontroller = "pac"\nduration = 2.0\n'
                                       "soft_start = 0.0\n[supervisor]\nmax_missed_in_row = 20\n")
    argv = ["hw", "run", str(tmp_path / "arm.toml"), "--backend", "sim", "--out", str(tmp_path / "log")]
    assert main([*argv, "--json"]) == 4
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["status"] == "completed_late" and summary["max_missed_fraction"] == 0.01
    assert summary["timing"]["missed"] == 15
    err = " ".join(captured.err.split())
    assert "warning: the run completed late: 1.5 % of its deadlines were missed" in err
    assert "above supervisor.max_missed_fraction = 1 %; exit 4" in err
    assert json.loads((tmp_path / "log" / "run.json").read_text())["status"] == "completed_late"
    (tmp_path / "arm.toml").write_text((tmp_path / "arm.toml").read_text() + "max_missed_fraction = 0.05\n")
    assert main(argv) == 0
    assert capsys.readouterr().out.startswith("completed: 1001 samples")


def test_a_skip_schedule_is_for_unpaced_runs_and_whole_cycles(tmp_path):
    cfg = config()
    for skip, paced in (({10: 2}, True), ({0: 2}, False), ({10: 0}, False), ({10: 1.5}, False), ({True: 1}, False)):
        with pytest.raises(ParameterError, match="skip"):
            run(cfg, SimBackend(build_setup(cfg)), None, paced=paced, skip=skip)


def test_late_cycles_are_blamed_on_the_bus_and_a_simulated_or_emulated_arm_is_named(tmp_path):
    """Late reads (bus I/O) on the sim backend: the run says the lateness was the simulated arm's
    answering, not the controller's and not a real bus; on a pty port it names the emulator, and on a
    serial adapter the arm's bus (issue 21, item 1)."""
    from adaptarm.hardware.dynamixel import emulated_port
    from adaptarm.hardware.runner import lateness

    out = _late_run(tmp_path, LATE, max_missed_fraction=0.01)
    assert out.status == "completed_late" and out.timing["late_by"] == {"wake-up": 0, "bus I/O": 15, "compute": 0}
    assert out.timing["io_p99_us"] > 0 and "mostly waiting on the bus (15 of 15 late cycles" in out.timing["lateness"]
    assert "a simulated arm" in out.timing["lateness"] and "not the arm's lateness" in out.timing["lateness"]
    assert json.loads((tmp_path / "run.json").read_text())["timing"]["lateness"] == out.timing["lateness"]
    timing = {**out.timing}
    pty = lateness(timing, {"port": "/dev/pts/7", "emulated": emulated_port("/dev/pts/7")}, 0.002)
    usb = lateness(timing, {"port": "/dev/ttyUSB0", "emulated": emulated_port("/dev/ttyUSB0")}, 0.002)
    assert "/dev/pts/7 is a pseudo-terminal: the emulator" in pty and "the arm's bus answered late" in usb
    compute = lateness({**timing, "late_by": {"wake-up": 1, "bus I/O": 0, "compute": 9}}, {"emulated": None}, 0.002)
    assert compute.startswith("mostly in the controller's own computation (9 of 10 late cycles")
    assert lateness({**timing, "late_by": {"wake-up": 0, "bus I/O": 0, "compute": 0}, "skipped": 0}, {}, 0.002) is None
