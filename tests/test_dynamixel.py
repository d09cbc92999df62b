"""The dynamixel backend, unchanged, through the real dynamixel-sdk and pyserial over a pseudo-terminal
against the bus emulator: protocol, a tracked run, and every fault the supervisor must catch.

The faults and the signals run on a simulated clock (tests/support_bus.py): the runner, the emulator's
plant and its watchdogs follow a fake clock, so what trips, when, and what the servos are left at
does not depend on how busy the machine is.  The tracked run follows the wall clock (``wallclock``)."""

import os
import random
import signal
import time

import numpy as np
import pytest

sdk = pytest.importorskip("dynamixel_sdk")

from adaptarm.hardware import build_setup, load_log, parse_config, run  # noqa: E402
from adaptarm.hardware import dxl_protocol as P  # noqa: E402
from adaptarm.hardware.emulator import BusEmulator  # noqa: E402
from adaptarm.hardware.log import read_log_table  # noqa: E402
from adaptarm.hardware.runner import make_backend  # noqa: E402
from adaptarm.scenarios import get_scenario  # noqa: E402

from .support_bus import patient_sdk, simulated_bus  # noqa: E402

CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 2.0, "soft_start": 0.0, "log_chunk": 100,
       "settings": {"servos": [2.0, 1.0]},
       # a long Bus Watchdog: this process's stalls beside the emulator are not what is tested here
       "dynamixel": {"ids": [[1, 2], [3]], "directions": [1.0, -1.0], "offsets": [3.14159265, 3.14159265],
                     "bus_watchdog_ms": 1000},
       # the emulator shares this process (and its GIL) with the loop: late cycles are not what is tested here
       "supervisor": {"max_missed_in_row": None, "frozen_cycles": 25}}
# on the simulated clock no cycle is late: the supervisor's deadline rules at their defaults
SIMULATED = {**CFG, "supervisor": {"frozen_cycles": 25}}
H = 0.002  # [s] the control period (500 Hz)


@pytest.fixture
def emulator(monkeypatch):
    patient_sdk(monkeypatch)
    with BusEmulator(parse_config(CFG)) as emu:
        yield emu


@pytest.fixture
def simulated(monkeypatch):
    """``(clock, emulator)``: the emulator in lockstep with a fake clock (tests/support_bus.py)."""
    with simulated_bus(parse_config(SIMULATED), monkeypatch) as bus:
        yield bus


def _run_simulated(clock, emulator, cfg, out):
    """A paced run of ``cfg`` through the SDK on the emulator, on the simulated clock."""
    setup = build_setup(cfg)
    return run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), out, setup=setup, clock=clock,
               sleep=clock.sleep)


def test_our_crc_and_packets_match_the_sdk():
    ph = sdk.Protocol2PacketHandler()
    rng = random.Random(3)
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))
        assert P.crc16(data) == ph.updateCRC(0, list(data), len(data))
    body = bytes([0x55, 0x00, 0xFF, 0xFF, 0xFD, 0x01])  # stuffing needed
    assert P.unstuff(P.stuff(body)) == body and P.stuff(body).count(0xFD) == 2


def test_the_emulator_speaks_protocol_2_to_the_sdk(emulator):
    port = sdk.PortHandler(emulator.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = sdk.PacketHandler(2.0)
    assert ph.ping(port, 1) == (P.XM540_W270, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT  # nobody there
    assert ph.write1ByteTxRx(port, 1, 11, 16) == (sdk.COMM_SUCCESS, 0)  # operating mode, torque off: allowed
    assert ph.read1ByteTxRx(port, 1, 11) == (16, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 3)[1] == P.ERR_ACCESS  # EEPROM with the torque on: refused
    writer = sdk.GroupSyncWrite(port, ph, 100, 2)
    writer.addParam(1, list(P.to_bytes(-300, 2)))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupSyncRead(port, ph, 124, 23)
    reader.addParam(1)
    reader.addParam(3)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert P.signed(reader.getData(1, 124, 2), 2) == -300  # present PWM follows goal PWM while driving
    assert reader.getData(3, 124, 2) == 0
    position = reader.getData(1, 132, 4)
    assert abs(position - 2048) < 20  # offset pi: mid-range at q = 0
    emulator.inject("bad_crc", 1)
    assert ph.read4ByteTxRx(port, 1, 132)[1] == sdk.COMM_RX_CORRUPT
    port.closePort()


@pytest.mark.wallclock
def test_a_paced_run_through_the_sdk_tracks_and_agrees_with_the_offline_simulation(tmp_path, monkeypatch):
    """Real time on purpose: the loop paced by the wall clock, the emulator's plant in its own thread.
    Its bounds follow the run's own missed deadlines, and a reply that a busy machine delays is waited
    for (the SDK made patient).  A machine too loaded to keep 500 Hz beside the emulator is held to
    what the supervisor guarantees, not to tracking."""
    patient_sdk(monkeypatch)
    cfg = parse_config({**CFG, "duration": 10.0, "dynamixel": {**CFG["dynamixel"], "gear": [1.0, 2.0]}})
    with BusEmulator(cfg) as emulator:
        setup = build_setup(cfg)
        out = run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), tmp_path, setup=setup)
        state = emulator.state()
    missed = out.timing["missed_fraction"]
    if missed < 0.3:  # late: over 1 % missed on a loaded machine
        assert out.status in ("completed", "completed_late"), (out.trip, out.timing)
    else:
        # at a load of 6-7 on 2 cores 75-85 % of the deadlines were missed, the law ran at a fraction
        # of its rate, and 2 runs of 3 lost the arm to a joint limit at 8.7 s: then the supervisor
        # must have stopped it on a rule of the arm's motion, in time (never a bus error: it waits)
        assert out.status in ("completed", "completed_late") or (
            out.status == "tripped" and out.trip.rule in ("position_limit", "speed_limit", "frozen_reading")), \
            (out.trip, out.timing)
    assert out.stop_errors == [] and all(s["torque"] == 0 and s["goal_pwm"] == 0 and s["mode"] == P.MODE_PWM
                                         for s in state.values()), (out.stop_errors, state)
    log = load_log(tmp_path)
    sc = get_scenario("qarm-deficiency60")
    offline = sc.run(sc.settings({"t_final": 10.0, "servos": [2.0, 1.0]}), "pac")
    # cycles the loop skipped (it woke after the next deadline: the emulator shares this process and
    # its GIL) are missing from the log; the others sit on the offline run's grid, every cycle up to
    # the last logged is run or skipped, and the log's late cycles are the outcome's
    k = np.rint(log.t / setup.options.period).astype(int)
    assert len(k) + out.timing["skipped"] == k[-1] + 1 and np.all(np.diff(k) >= 1)
    assert out.status == "tripped" or k[-1] + 1 == len(offline.t)
    late = read_log_table(tmp_path)[1].column("missed").to_numpy()  # NaN in a tripping reading's row
    assert int(np.nansum(late)) + out.timing["skipped"] == out.timing["missed"], out.timing
    # the same plant, integrated in real time at 1 kHz, read through the servos' registers (4096
    # counts per turn, speed in steps of 0.229 rev/min = 0.024 rad/s) with the loop's timing jitter:
    # what differs from the offline run is within a fraction of a degree, and tracking is alike.  How
    # closely depends on how many cycles ran late: late cycles hold a duty longer than the offline
    # run does, skipped ones leave the arm to itself (timing is not what this test measures)
    gap = np.max(np.abs(log.q - offline.q[k]))
    rms, rms_offline = np.sqrt(np.mean(log.e**2, axis=0)), np.sqrt(np.mean(offline.e**2, axis=0))
    if missed < 0.005:
        assert gap < np.radians(0.6) and np.all(rms < 2.0 * rms_offline), (np.degrees(gap), out.timing)
    if missed < 0.3:
        assert gap < np.radians(1.5) and np.all(rms < np.radians(1.0)), (np.degrees(gap), np.degrees(rms), out.timing)


@pytest.mark.parametrize(("fault", "rule"), [
    ("no_reply", "communication"), ("bad_crc", "communication"), ("frozen", "frozen_reading"),
    ("overload", "hardware_error"), ("slow", "communication"),
])
def test_each_bus_fault_trips_the_supervisor_and_leaves_the_servos_off(simulated, tmp_path, monkeypatch, fault, rule):
    """The fault on servo 3 (joint 2) from 0.5 s of the simulated clock: the cycle at 0.5 s trips (a
    frozen read-out: 25 identical readings later), zero PWM, every servo left at torque off."""
    clock, emulator = simulated
    cfg = parse_config(SIMULATED)
    slow = patient_sdk(monkeypatch) + 0.5  # a slow reply: later than the SDK waits
    clock.at(0.5, lambda: emulator.inject(fault, 3, delay=slow))
    out = _run_simulated(clock, emulator, cfg, tmp_path)
    assert clock.fired == [0.5]
    assert out.status == "tripped" and out.trip.rule == rule, out.trip
    assert out.timing["missed"] == 0  # the simulated clock: no cycle was late
    log = load_log(tmp_path)
    if fault == "frozen":  # the read-out froze at 0.498 s's values: 25 identical readings end at 0.5 + 24 h
        assert out.trip.time == pytest.approx(0.5 + 24 * H, abs=1e-9) and out.trip.joint == 2, out.trip
    else:
        assert out.trip.time == pytest.approx(0.5, abs=1e-9), out.trip
    if rule == "communication":  # no reading to log: the last row is the cycle before
        assert log.t[-1] == pytest.approx(out.trip.time - H, abs=1e-9)
    else:  # the reading that tripped it, with the zero PWM that went out
        assert log.t[-1] == pytest.approx(out.trip.time, abs=1e-9) and np.all(log.duty[-1] == 0.0)
    if fault == "overload":
        assert out.trip.joint == 2 and out.trip.value == P.HW_OVERLOAD
    emulator.inject("clear", 3)
    # a slow servo still works through the stop's packets (each reply late): wait for them, not a time
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in emulator.state().values()):
        time.sleep(0.05)
    state = emulator.state()
    assert all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in state.values()), state
    assert log.meta["status"] == "tripped"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_transfer_still_leaves_every_servo_off(simulated, tmp_path, monkeypatch, sig):
    """The signal arrives while the SDK reads the reply to cycle 200's sync read (0.4 s of the simulated
    clock): that transfer completes, the run stops before the next cycle, and every servo is off."""
    clock, emulator = simulated
    cfg = parse_config({**SIMULATED, "duration": 5.0})
    armed, sent = [], []
    read_port = sdk.PortHandler.readPort

    def reading(port, length):
        if armed and not sent:  # mid-transfer: the request is out, its reply not yet read
            sent.append(clock.elapsed)
            os.kill(os.getpid(), sig)
        return read_port(port, length)

    monkeypatch.setattr(sdk.PortHandler, "readPort", reading)
    clock.at(0.4, lambda: armed.append(True))
    out = _run_simulated(clock, emulator, cfg, tmp_path)
    assert len(sent) == 1 and sent[0] == pytest.approx(0.4, abs=H)
    assert out.status == "interrupted" and out.stop_errors == [] and out.trip.rule == "interrupted"
    assert out.trip.detail == f"{sig.name} received" and out.trip.time == pytest.approx(0.4, abs=1e-9)
    assert all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in emulator.state().values()), emulator.state()
    log = load_log(tmp_path)
    assert log.meta["status"] == "interrupted"
    assert log.t[-1] == pytest.approx(0.4, abs=1e-9) and log.t.shape == (201,)  # the cycle it came in completed
