"""The dynamixel backend, unchanged, through the real dynamixel-sdk and pyserial over a pseudo-terminal
against the bus emulator: protocol, a tracked run, and every fault the supervisor must catch."""

import random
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

CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 2.0, "soft_start": 0.0, "log_chunk": 100,
       "settings": {"servos": [2.0, 1.0]},
       # a long Bus Watchdog: this process's stalls beside the emulator are not what is tested here
       "dynamixel": {"ids": [[1, 2], [3]], "directions": [1.0, -1.0], "offsets": [3.14159265, 3.14159265],
                     "bus_watchdog_ms": 1000},
       # the emulator shares this process (and its GIL) with the loop: late cycles are not what is tested here
       "supervisor": {"max_missed_in_row": None, "frozen_cycles": 25}}


@pytest.fixture
def emulator():
    with BusEmulator(parse_config(CFG)) as emu:
        yield emu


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


def test_a_paced_run_through_the_sdk_tracks_and_agrees_with_the_offline_simulation(tmp_path):
    cfg = parse_config({**CFG, "duration": 10.0, "dynamixel": {**CFG["dynamixel"], "gear": [1.0, 2.0]}})
    with BusEmulator(cfg) as emulator:
        setup = build_setup(cfg)
        out = run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), tmp_path, setup=setup)
        state = emulator.state()
    assert out.status in ("completed", "completed_late"), out.trip  # late: over 1 % missed on a loaded machine
    log = load_log(tmp_path)
    sc = get_scenario("qarm-deficiency60")
    offline = sc.run(sc.settings({"t_final": 10.0, "servos": [2.0, 1.0]}), "pac")
    # the same plant, integrated in real time at 1 kHz, read through the servos' registers (4096
    # counts per turn, speed in steps of 0.229 rev/min = 0.024 rad/s) with the loop's timing jitter:
    # what differs from the offline run is within a fraction of a degree, and tracking is alike
    # cycles the loop skipped (it woke after the next deadline: the emulator shares this process and
    # its GIL) are missing from the log; the others sit on the offline run's grid
    k = np.rint(log.t / setup.options.period).astype(int)
    assert len(k) + out.timing["skipped"] == len(offline.t) and np.all(np.diff(k) >= 1)
    late = read_log_table(tmp_path)[1].column("missed").to_numpy()
    assert int(late.sum()) + out.timing["skipped"] == out.timing["missed"], out.timing
    gap = np.max(np.abs(log.q - offline.q[k]))
    rms, rms_offline = np.sqrt(np.mean(log.e**2, axis=0)), np.sqrt(np.mean(offline.e**2, axis=0))
    assert np.all(rms < np.radians(1.0)), (np.degrees(rms), out.timing)
    # how closely the run follows the offline one depends on how many cycles ran late: late cycles
    # hold a duty longer than the offline run does (timing is not what this test measures; a machine
    # too loaded to keep a 500 Hz loop beside the emulator is only held to the tracking bound above)
    missed = out.timing["missed_fraction"]
    if missed < 0.005:
        assert gap < np.radians(0.6) and np.all(rms < 2.0 * rms_offline), (np.degrees(gap), out.timing)
    elif missed < 0.3:
        assert gap < np.radians(1.5) and np.all(rms < 2.0 * rms_offline), (np.degrees(gap), out.timing)
    assert all(s["torque"] == 0 and s["goal_pwm"] == 0 and s["mode"] == P.MODE_PWM for s in state.values())

@pytest.mark.parametrize(("fault", "rule"), [
    ("no_reply", "communication"), ("bad_crc", "communication"), ("frozen", "frozen_reading"),
    ("overload", "hardware_error"), ("slow", "communication"),
])
def test_each_bus_fault_trips_the_supervisor_and_leaves_the_servos_off(emulator, tmp_path, fault, rule):
    import threading

    cfg = parse_config(CFG)
    setup = build_setup(cfg)
    timer = threading.Timer(0.5, emulator.inject, (fault, 3), {"delay": 0.2})
    timer.start()
    out = run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), tmp_path, setup=setup)
    timer.join()
    assert out.status == "tripped" and out.trip.rule == rule, out.trip
    if fault == "overload":
        assert out.trip.joint == 2 and out.trip.value == P.HW_OVERLOAD
    emulator.inject("clear", 3)
    deadline = time.time() + 3.0  # a slow servo is still working through the stop's packets
    while time.time() < deadline and not all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in emulator.state().values()):
        time.sleep(0.05)
    state = emulator.state()
    assert all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in state.values()), state
    log = load_log(tmp_path)
    assert log.t[-1] >= 0.45 and log.meta["status"] == "tripped"


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_mid_transfer_still_leaves_every_servo_off(emulator, tmp_path, sig):
    import os
    import signal
    import threading

    cfg = parse_config({**CFG, "duration": 5.0})
    setup = build_setup(cfg)
    timer = threading.Timer(0.4, os.kill, (os.getpid(), getattr(signal, sig)))
    timer.start()
    out = run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), tmp_path, setup=setup)
    timer.join()
    assert out.status == "interrupted" and out.stop_errors == [] and out.trip.rule == "interrupted"
    assert all(s["goal_pwm"] == 0 and s["torque"] == 0 for s in emulator.state().values()), emulator.state()
    assert load_log(tmp_path).meta["status"] == "interrupted"
