"""A dead or frozen controller leaves no servo driving: the Dynamixel Bus Watchdog (address 98) as the
backend sets it and the emulator honours it, a runner killed with SIGKILL or frozen with SIGSTOP, and
the QArm board's watchdog through the recording fake of the Quanser SDK (tests/test_quanser.py).

The register's rules, the backend's set-up and stop, and a controller that stalls in-process run on a
simulated clock (tests/support_bus.py): the silence that expires a watchdog is the fake clock moved
on.  What needs a second process (SIGKILL, SIGSTOP) or the emulator's own plant thread follows the wall
clock (``wallclock``), with bounds that scale with the machine's load."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

sdk = pytest.importorskip("dynamixel_sdk")

from adaptarm.errors import ParameterError  # noqa: E402
from adaptarm.hardware import BackendError, build_setup, load_log, parse_config, run  # noqa: E402
from adaptarm.hardware import dxl_protocol as P  # noqa: E402
from adaptarm.hardware.dynamixel import bus_watchdog_units  # noqa: E402
from adaptarm.hardware.emulator import BusEmulator  # noqa: E402
from adaptarm.hardware.runner import make_backend  # noqa: E402

from .support_bus import PATIENT_LATENCY_MS, patient_sdk, simulated_bus  # noqa: E402
from .support_clock import load_factor  # noqa: E402

CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 2.0, "soft_start": 0.0, "log_chunk": 100,
       "settings": {"servos": [2.0, 1.0]},
       # a long Bus Watchdog unless a test sets its own: this process's stalls are not what is tested
       "dynamixel": {"ids": [[1, 2], [3]], "directions": [1.0, -1.0], "offsets": [3.14159265, 3.14159265],
                     "bus_watchdog_ms": 1000},
       # the emulator shares this process (and its GIL) with the loop: late cycles are not what is tested here
       "supervisor": {"max_missed_in_row": None, "max_missed_fraction": None, "frozen_cycles": 25}}
# on the simulated clock no cycle is late: the supervisor's deadline rules at their defaults
SIMULATED = {**CFG, "supervisor": {"frozen_cycles": 25}}


def _sdk_port(emulator):
    port = sdk.PortHandler(emulator.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    return port, sdk.PacketHandler(2.0)


def _simulated(monkeypatch, **changes):
    """``(clock, emulator, cfg)``: the emulator of SIMULATED updated with ``changes`` on a fake clock."""
    cfg = parse_config({**SIMULATED, **changes})
    return simulated_bus(cfg, monkeypatch), cfg


def _run_on(clock, cfg, backend, out, setup):
    return run(cfg, backend, out, setup=setup, clock=clock, sleep=clock.sleep)


def _wait_for(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# -- the register, as the e-manual describes it --------------------------------------------------

def test_the_emulated_bus_watchdog_stops_a_silent_servo_locks_its_goal_and_clears_on_zero(monkeypatch):
    bus, _ = _simulated(monkeypatch)
    with bus as (clock, emu):
        port, ph = _sdk_port(emu)
        assert ph.write1ByteTxRx(port, 3, 11, P.MODE_PWM) == (sdk.COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 3, 64, 1) == (sdk.COMM_SUCCESS, 0)
        assert ph.write2ByteTxRx(port, 3, 100, 200) == (sdk.COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 3, 98, 128)[1] == P.ERR_DATA_RANGE  # 1..127 units only
        assert ph.write1ByteTxRx(port, 3, 98, 2) == (sdk.COMM_SUCCESS, 0)  # 40 ms
        armed_at = emu.state()[3]["heard"]
        assert armed_at == clock.now
        clock.advance(0.039)  # silence, within the watchdog time: still driving
        assert emu.state()[3]["driving"] and emu.state()[3]["watchdog"] == 2
        clock.advance(0.002)  # silence for longer than the watchdog time
        state = emu.state()[3]
        assert not state["driving"]
        assert state["watchdog"] == -1 and state["torque"] == 1 and state["goal_pwm"] == 200
        assert state["expired_at"] == pytest.approx(armed_at + 0.040, abs=1e-9)
        # the plant stopped being driven at the first step after the expiry (joint 2 is servo 3)
        driven = emu.joints_state()["driven_until"][1]
        assert armed_at < driven <= state["expired_at"] + emu.step + 1e-9
        assert ph.read2ByteTxRx(port, 3, 124)[0] == 0  # present PWM: nothing applied
        # goal values are read-only until the watchdog is cleared; only 0 clears it
        assert ph.write2ByteTxRx(port, 3, 100, 100)[1] == P.ERR_DATA_RANGE
        assert ph.write1ByteTxRx(port, 3, 98, 5)[1] == P.ERR_DATA_RANGE
        assert ph.read1ByteTxRx(port, 3, 98)[0] == P.WATCHDOG_EXPIRED
        assert ph.write1ByteTxRx(port, 3, 98, 0) == (sdk.COMM_SUCCESS, 0)
        assert ph.write2ByteTxRx(port, 3, 100, 100) == (sdk.COMM_SUCCESS, 0)
        state = emu.state()[3]
        assert state["watchdog"] == 0 and state["driving"] and state["expired_at"] is None
        # with the torque off the watchdog does not watch
        assert ph.write1ByteTxRx(port, 3, 64, 0) == (sdk.COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 3, 98, 1) == (sdk.COMM_SUCCESS, 0)
        clock.advance(0.1)
        assert emu.state()[3]["watchdog"] == 1
        port.closePort()


@pytest.mark.wallclock
def test_the_emulated_plant_moves_in_real_time_without_requests(monkeypatch):
    """Real time on purpose: the plant thread steps on the wall clock, with no packet to wake it."""
    patient_sdk(monkeypatch)
    with BusEmulator(parse_config(CFG)) as emu:
        port, ph = _sdk_port(emu)
        for i in (1, 2, 3):
            assert ph.write1ByteTxRx(port, i, 11, P.MODE_PWM) == (sdk.COMM_SUCCESS, 0)
            assert ph.write1ByteTxRx(port, i, 64, 1) == (sdk.COMM_SUCCESS, 0)
        k0 = emu.plant.k
        time.sleep(0.3)  # no packet meanwhile
        assert emu.plant.k - k0 >= 50  # 1 kHz plant steps went on by themselves (>= 17 % of real time)
        port.closePort()


def test_an_empty_packet_does_not_kill_the_bus():
    with BusEmulator(parse_config(CFG)) as emu:
        os.write(emu.slave, P.HEADER + bytes([1, 2, 0]) + b"\x00\x00")  # length 2: no instruction byte
        os.write(emu.slave, P.HEADER + bytes([1, 0, 0]))  # length 0
        emu.settle(2 * len(P.HEADER) + 8)  # the bus has read both and gone on
        assert emu.requests == 2 and emu.thread.is_alive()
        port, ph = _sdk_port(emu)
        port.clearPort()
        assert ph.ping(port, 1) == (P.XM540_W270, sdk.COMM_SUCCESS, 0)
        assert emu.thread.is_alive()
        port.closePort()


# -- the backend ---------------------------------------------------------------------------------

def test_the_watchdog_setting():
    assert bus_watchdog_units("auto", 0.002) == 1  # 5 periods = 10 ms: one 20 ms unit
    assert bus_watchdog_units("auto", 0.01) == 3  # 50 ms -> 60 ms
    assert bus_watchdog_units(40, 0.002) == 2 and bus_watchdog_units("off", 0.002) == 0
    assert bus_watchdog_units("auto", 1.0) == 127  # 5 s capped at the register's 2540 ms: still > 2 periods
    with pytest.raises(ParameterError, match="dynamixel.bus_watchdog_ms"):
        bus_watchdog_units(20, 0.05)  # 20 ms < two 50 ms periods: it would stop between cycles
    with pytest.raises(ParameterError, match="dynamixel.bus_watchdog_ms"):
        bus_watchdog_units("auto", 2.0)  # even 2540 ms is under two 2 s periods
    cfg = parse_config({**CFG, "dynamixel": {**CFG["dynamixel"], "bus_watchdog_ms": 40.0}})
    assert cfg.dynamixel.bus_watchdog_ms == 40 and isinstance(cfg.dynamixel.bus_watchdog_ms, int)
    for bad in (30, 0, 2560, -20):
        with pytest.raises(ParameterError, match="dynamixel.bus_watchdog_ms"):
            parse_config({**CFG, "dynamixel": {**CFG["dynamixel"], "bus_watchdog_ms": bad}})
    with pytest.raises(ParameterError, match="bus_watchdog_ms"):
        parse_config({**CFG, "dynamixel": {**CFG["dynamixel"], "bus_watchdog_ms": "never"}})


def test_open_arms_the_watchdog_and_clears_an_expiry_an_earlier_run_left(tmp_path, monkeypatch):
    bus, cfg = _simulated(monkeypatch, duration=0.3, dynamixel={**CFG["dynamixel"], "bus_watchdog_ms": 60})
    with bus as (clock, emu):
        with emu.lock:  # as a killed run leaves it: torque on, expired, goal values locked
            for s in emu.servos.values():
                s.set(P.OPERATING_MODE, P.MODE_PWM)
                s.set(P.TORQUE_ENABLE, 1)
                s.set(P.GOAL_PWM, 250)
                s.set(P.BUS_WATCHDOG, P.WATCHDOG_EXPIRED)
                s.expired_at = 0.0
        setup = build_setup(cfg)
        backend = make_backend("dynamixel", cfg, setup, emu.port)
        armed = []
        original = backend._write

        def spy(dxl_id, field, value):
            if field == P.BUS_WATCHDOG:
                armed.append((dxl_id, value, emu.state()[dxl_id]["torque"]))
            original(dxl_id, field, value)

        backend._write = spy
        out = _run_on(clock, cfg, backend, tmp_path, setup)
        state = emu.state()
    assert out.status == "completed" and out.stop_errors == [], (out.trip, out.stop_errors)
    # cleared with the torque off, armed (3 units) on every servo once all are set up, cleared at the stop
    assert armed[:3] == [(1, 0, 0), (2, 0, 0), (3, 0, 0)]
    assert [a[:2] for a in armed[3:6]] == [(1, 3), (2, 3), (3, 3)] and all(a[2] == 1 for a in armed[3:6])
    assert [a[:2] for a in armed[6:]] == [(1, 0), (2, 0), (3, 0)]
    assert all(s["torque"] == 0 and s["goal_pwm"] == 0 and s["watchdog"] == 0 for s in state.values()), state
    assert json.loads((tmp_path / "run.json").read_text())["backend"]["bus_watchdog_ms"] == 60


def test_a_stall_longer_than_the_watchdog_stops_the_servos_and_trips_the_run(tmp_path, monkeypatch):
    bus, cfg = _simulated(monkeypatch, duration=3.0, dynamixel={**CFG["dynamixel"], "bus_watchdog_ms": 40})
    with bus as (clock, emu):
        setup = build_setup(cfg)
        backend = make_backend("dynamixel", cfg, setup, emu.port)
        original = backend.write
        stalled, writes = [], []

        def write(duty):
            original(duty)
            writes.append(1)
            if not stalled and len(writes) == 150:  # a frozen controller: 0.3 s without a packet
                stalled.append(clock.now)
                clock.advance(0.3)

        backend.write = write
        out = _run_on(clock, cfg, backend, tmp_path, setup)
        state, arm = emu.state(), emu.joints_state()
    assert out.status == "tripped" and out.trip.rule == "communication", out.trip
    assert "Bus Watchdog expired" in out.trip.detail and out.stop_errors == []
    # cycle 149 stalled after its write (0.298 s); cycle 150 wakes at 0.598 s, skips to cycle 299 and
    # finds the servos stopped (the skip's watchdog check)
    assert out.trip.time == pytest.approx(0.598, abs=1e-9), out.trip
    # the servos stopped by themselves 40 ms after the last packet, within one plant step
    assert np.all(arm["driven_until"] <= stalled[0] + 0.040 + emu.step + 1e-9), (arm["driven_until"] - stalled[0])
    assert np.all(arm["driven_until"] > stalled[0] + 0.040 - emu.step), (arm["driven_until"] - stalled[0])
    assert all(s["torque"] == 0 and s["goal_pwm"] == 0 and s["watchdog"] == 0 for s in state.values()), state
    assert load_log(tmp_path).meta["status"] == "tripped"


def test_a_stop_whose_torque_off_is_lost_leaves_the_watchdog_armed(tmp_path, monkeypatch):
    bus, cfg = _simulated(monkeypatch, duration=0.3, dynamixel={**CFG["dynamixel"], "bus_watchdog_ms": 40})
    with bus as (clock, emu):
        setup = build_setup(cfg)
        backend = make_backend("dynamixel", cfg, setup, emu.port)
        original, stop = backend._write, backend.stop
        stopping = []

        def lossy(dxl_id, field, value):  # the stop's torque-off of servo 3 never gets through
            if stopping and field == P.TORQUE_ENABLE and dxl_id == 3:
                raise BackendError("servo 3, write 64: [TxRxResult] There is no status packet!")
            original(dxl_id, field, value)

        def stop_lossily():
            stopping.append(1)
            stop()

        backend._write, backend.stop = lossy, stop_lossily
        out = _run_on(clock, cfg, backend, tmp_path, setup)
        assert emu.state()[3]["driving"]  # its torque on, its watchdog armed, just fed by the stop
        clock.advance(0.041)  # silent for longer than the watchdog time
        state = emu.state()
    assert out.status == "stop_failed" and any("servo 3" in e for e in out.stop_errors), out.stop_errors
    assert state[3]["torque"] == 1 and state[3]["watchdog"] == -1  # armed, so it expired and stopped
    assert all(state[i]["torque"] == 0 and state[i]["watchdog"] == 0 for i in (1, 2)), state


def test_a_stall_is_checked_against_the_watchdog_when_the_runner_skips_cycles(tmp_path, monkeypatch):
    bus, cfg = _simulated(monkeypatch, duration=1.0, dynamixel={**CFG["dynamixel"], "bus_watchdog_ms": 40})
    with bus as (clock, emu):
        setup = build_setup(cfg)
        backend = make_backend("dynamixel", cfg, setup, emu.port)
        backend.open()
        backend.write(np.array([0.1, 0.1]))
        backend.skipped(1)  # armed and fed: nothing to report
        clock.advance(0.3)  # silent past the watchdog
        with pytest.raises(BackendError, match="Bus Watchdog expired"):
            backend.skipped(150)
        backend.stop()
        backend.close()
        assert all(s["torque"] == 0 and s["watchdog"] == 0 for s in emu.state().values())


# -- a dead or frozen controller process -------------------------------------------------------------

WATCHDOG_MS = 200  # long beside the runner's own stalls on a loaded machine; short beside the pauses
# the command line in another process, its SDK as patient as this one's (support_bus.patient_sdk): an
# emulator on a busy machine answers late, which is not what these tests are about
PATIENT_CLI = ("import sys\nimport dynamixel_sdk.port_handler as port_handler\n"
               f"port_handler.LATENCY_TIMER = {PATIENT_LATENCY_MS}\nfrom adaptarm.cli import entry\nentry()\n")


def _start_runner(tmp_path, emu):
    """``adaptarm hw run`` on the emulator in another process; returns it once it drives the servos."""
    toml = tmp_path / "hw.toml"
    toml.write_text(
        'scenario = "qarm-deficiency60"\ncontroller = "pac"\nduration = 60.0\nsoft_start = 0.0\n'
        '[settings]\nservos = [2.0, 1.0]\n'
        f'[dynamixel]\nids = [[1, 2], [3]]\ndirections = [1.0, -1.0]\noffsets = [3.14159265, 3.14159265]\n'
        f'bus_watchdog_ms = {WATCHDOG_MS}\n'
        '[supervisor]\nmax_missed_in_row = 1000000\nfrozen_cycles = 25\n')
    proc = subprocess.Popen([sys.executable, "-c", PATIENT_CLI, "hw", "run", str(toml), "--backend", "dynamixel",
                             "--port", emu.port, "--out", str(tmp_path / "log")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def driving():
        if proc.poll() is not None:
            raise AssertionError(f"the runner ended before it was stopped: {proc.communicate()[0]}")
        return all(s["driving"] and s["goal_pwm"] != 0 for s in emu.state().values())

    _wait_for(driving, 300.0, "the runner to drive the servos (a first run may compile)")
    time.sleep(0.3)
    assert proc.poll() is None
    return proc


def _assert_stopped_within_the_watchdog_time(emu, silent_from):
    """Every servo expired its watchdog the watchdog time after the last packet it heard, and the plant
    was driven until then at most (the emulator's own rule, on its clock: exact however loaded the
    machine); the last packet came soon after ``silent_from`` (the wall clock: a bound that scales)."""
    wd = WATCHDOG_MS / 1000
    _wait_for(lambda: all(s["watchdog"] == -1 for s in emu.state().values()), (wd + 5.0) * load_factor(),
              "every watchdog to expire")
    state, arm = emu.state(), emu.joints_state()
    for i, s in state.items():
        assert not s["driving"] and s["expired_at"] == pytest.approx(s["heard"] + wd, abs=1e-9), (i, s)
        # the last packet the servo heard was the runner's last (those still in the pseudo-terminal's
        # buffer when it stopped are read a little later: later still on a busy machine)
        assert s["heard"] <= silent_from + 0.1 * load_factor(), (i, s["heard"] - silent_from, load_factor())
    latest = max(s["expired_at"] for s in state.values())
    assert np.all(arm["driven_until"] <= latest + emu.step + 1e-9), (arm["driven_until"] - silent_from)
    return state, arm


@pytest.mark.wallclock
def test_a_killed_runner_leaves_every_servo_stopped_within_the_watchdog_time(tmp_path, monkeypatch):
    patient_sdk(monkeypatch)
    cfg = parse_config(CFG)
    with BusEmulator(cfg) as emu:
        proc = _start_runner(tmp_path, emu)
        killed_at = time.perf_counter()
        proc.kill()
        proc.wait(timeout=30)
        _assert_stopped_within_the_watchdog_time(emu, killed_at)
        # nothing drives the arm any more: its speed decays under zero PWM (back-EMF braking)
        time.sleep(0.5)
        assert np.all(np.isfinite(emu.joints_state()["q"]))
        assert np.all(emu.joints_state()["driven_until"] <= killed_at + WATCHDOG_MS / 1000 + 0.1 * load_factor() + emu.step)
        # a new run clears the expiry and takes the arm (open: torque off, watchdog 0, ... re-armed)
        again = parse_config({**CFG, "duration": 0.2})
        setup = build_setup(again)
        out = run(again, make_backend("dynamixel", again, setup, emu.port), tmp_path / "again", setup=setup)
        assert out.status in ("completed", "completed_late", "tripped"), out
        assert out.trip is None or out.trip.rule != "communication", out.trip
        assert all(s["torque"] == 0 and s["watchdog"] == 0 for s in emu.state().values())


@pytest.mark.wallclock
def test_a_frozen_runner_stops_the_servos_and_trips_when_it_resumes(tmp_path):
    cfg = parse_config(CFG)
    lower, upper = np.radians([-85.0, -95.0]), np.radians([85.0, 75.0])
    with BusEmulator(cfg) as emu:
        proc = _start_runner(tmp_path, emu)
        frozen_at = time.perf_counter()
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            _assert_stopped_within_the_watchdog_time(emu, frozen_at)
            seen = []
            end = time.perf_counter() + 1.0  # the arm stays put meanwhile: nothing drives it
            while time.perf_counter() < end:
                seen.append(emu.joints_state()["q"])
                time.sleep(0.02)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        output = proc.communicate(timeout=60)[0]
        seen = np.array(seen)
        assert np.all(seen >= lower) and np.all(seen <= upper), np.degrees(seen)
        # on resume the runner finds its servos stopped: a trip, the stop clears the watchdogs
        assert proc.returncode == 1, output
        info = json.loads((tmp_path / "log" / "run.json").read_text())
        assert info["status"] == "tripped", info
        assert info["trip"]["rule"] in ("communication", "missed_deadlines"), info["trip"]
        state = emu.state()
        assert all(s["torque"] == 0 and s["goal_pwm"] == 0 and s["watchdog"] == 0 for s in state.values()), state


def test_hw_emulate_stops_cleanly_on_sigterm_and_ctrl_c(tmp_path):
    toml = tmp_path / "hw.toml"
    toml.write_text('scenario = "qarm-deficiency60"\n')
    for sig in (signal.SIGTERM, signal.SIGINT):
        proc = subprocess.Popen([sys.executable, "-m", "adaptarm.cli", "hw", "emulate", str(toml)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = proc.stdout.readline()  # the port, once the bus answers
        assert line.startswith("/dev/"), proc.communicate()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130 and "Traceback" not in err, (sig, proc.returncode, err)
