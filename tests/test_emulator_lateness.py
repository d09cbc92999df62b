"""Issue 21 item 1: the bus emulator keeps up, says when it did not, and the runner tells its lateness
(this machine's) from an arm's.

The emulator identifies itself (Model Information "AEMU") and counts the times it ran late itself
(its plant thread woke late, a reply went out late) in its servos' reserved bytes 14-19; the
``dynamixel`` backend reads the marker at open and, only then, the count.  Against the emulator the
supervisor's missed-in-a-row rule warns instead of tripping (``supervisor.missed_on_emulator``), and
the messages say whose lateness it was; against servos without the marker it trips exactly as before.
Everything but the last test runs on a simulated clock (tests/support_bus.py); the last is the README's
two commands, paced (``wallclock``).
"""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

sdk = pytest.importorskip("dynamixel_sdk")

from adaptarm.hardware import EmulatorLateWarning, build_setup, load_log, parse_config, run  # noqa: E402
from adaptarm.hardware import dxl_protocol as P  # noqa: E402
from adaptarm.hardware.dynamixel import EMULATOR, DynamixelBackend, waiting_port  # noqa: E402
from adaptarm.hardware.emulator import LATE, BusEmulator  # noqa: E402
from adaptarm.hardware.runner import make_backend  # noqa: E402

from .support_bus import patient_sdk, simulated_bus  # noqa: E402
from .support_clock import FakeClock, load_factor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CFG = {"scenario": "qarm-deficiency60", "controller": "pac", "duration": 1.0, "soft_start": 0.0, "log_chunk": 100,
       "settings": {"servos": [2.0, 1.0]},
       "dynamixel": {"ids": [[1, 2], [3]], "directions": [1.0, -1.0], "offsets": [3.14159265, 3.14159265],
                     "bus_watchdog_ms": 1000},
       "supervisor": {"frozen_cycles": 25}}  # the deadline rules at their defaults: 10 missed in a row
H = 0.002  # [s] the control period
STALL = (0.5, 0.6)  # [s] of the simulated clock: each read takes 3 ms, so every deadline in it is missed


def _sdk_port(emulator):
    port = sdk.PortHandler(emulator.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    return port, sdk.PacketHandler(2.0)


# -- the emulator: its marker and its own lateness -------------------------------------------------

@pytest.mark.parametrize("identify", [True, False])
def test_the_emulator_identifies_itself_to_the_backend_and_a_plain_one_does_not(monkeypatch, identify):
    with simulated_bus(parse_config(CFG), monkeypatch, identify=identify) as (clock, emulator):
        port, ph = _sdk_port(emulator)
        value, result, error = ph.read4ByteTxRx(port, 3, P.MODEL_INFORMATION[0])
        assert (result, error) == (sdk.COMM_SUCCESS, 0)
        assert value == (P.EMULATOR_MARKER if identify else 0)
        port.closePort()
        cfg = parse_config(CFG)
        backend = make_backend("dynamixel", cfg, build_setup(cfg), emulator.port)
        backend.open()
        try:
            assert backend.emulator is identify
            assert backend.describe()["emulated"] == (EMULATOR if identify else "a pseudo-terminal")
            report = backend.emulator_report()
            assert (report is not None) is identify
        finally:
            backend.stop()
            backend.close()


def test_the_emulator_counts_its_lateness_in_its_reserved_bytes_and_the_backend_reads_and_clears_it(monkeypatch):
    with simulated_bus(parse_config(CFG), monkeypatch) as (clock, emulator):
        emulator._late(0.9 * LATE)  # within the allowance: not counted
        emulator._late(0.0032)
        assert emulator.late_count == 1 and emulator.worst_late == pytest.approx(0.0032, abs=1e-12)
        port, ph = _sdk_port(emulator)
        data, result, error = ph.readTxRx(port, 2, P.EMULATOR_LATE_COUNT[0], 6)
        assert (result, error) == (sdk.COMM_SUCCESS, 0)
        assert int.from_bytes(bytes(data[:4]), "little") == 1 and int.from_bytes(bytes(data[4:]), "little") == 32
        port.closePort()
        cfg = parse_config(CFG)
        backend = make_backend("dynamixel", cfg, build_setup(cfg), emulator.port)
        backend.open()  # clears the count: a run reports its own
        try:
            assert backend.emulator_report()["late"] == 0
            emulator._late(0.002)
            emulator._late(0.0055)
            report = backend.emulator_report()
            assert report["late"] == 2 and report["worst_ms"] == pytest.approx(5.5, abs=1e-9), report
            assert report["load"] == pytest.approx(os.getloadavg()[0], abs=5.0)
        finally:
            backend.stop()
            backend.close()


def test_the_plant_thread_counts_a_late_wake_up_on_the_emulators_clock():
    """One pass of the plant thread on a fake clock whose sleep wakes 4 ms late: counted once, 4 ms;
    one that wakes on time is not."""
    clock = FakeClock()
    wake_late = [0.004, 0.0]
    emulator = BusEmulator(parse_config(CFG), clock=clock, sleep=lambda s: (clock.advance(s + wake_late[0]),
                                                                             emulator._stop.set()))
    try:
        emulator.plant.open()
        emulator.reading = emulator.plant.read()
        emulator._publish()
        emulator.t0 = clock.peek()
        emulator._run_plant()
        assert emulator.late_count == 1 and emulator.worst_late == pytest.approx(0.004, abs=1e-4)
        wake_late.pop(0)
        emulator._stop.clear()
        emulator._run_plant()
        assert emulator.late_count == 1
    finally:
        emulator.stop()


@pytest.mark.parametrize(("tick", "counted"), [(0.0015, 1), (0.0005, 0)])
def test_a_reply_that_goes_out_late_is_counted_and_a_slow_faults_delay_is_not(monkeypatch, tick, counted):
    """The bus thread alone, on a clock that moves ``tick`` per reading: a reply goes out one reading
    after its request was read, so ``tick`` after it."""
    patient_sdk(monkeypatch)
    emulator = BusEmulator(parse_config(CFG), clock=FakeClock(tick=tick))
    emulator.thread = threading.Thread(target=emulator.serve, daemon=True)
    emulator.thread.start()
    try:
        port, ph = _sdk_port(emulator)
        assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
        assert emulator.late_count == counted
        emulator.inject("slow", 1, delay=0.01)
        assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
        assert emulator.late_count == counted  # the fault's delay is not the emulator's lateness
        port.closePort()
    finally:
        emulator.stop()


# -- the runner: whose lateness, and what it does about it ------------------------------------------

def _stalled_run(clock, emulator, cfg, out, monkeypatch, emulator_late: bool):
    """A paced run on the simulated clock whose reads take 3 ms during STALL (the bus I/O late); the
    emulator counts itself 4 ms late at its start when ``emulator_late``."""
    read = DynamixelBackend.read

    def slow_read(self):
        reading = read(self)
        if STALL[0] <= clock.elapsed < STALL[1]:
            clock.advance(0.003)
        return reading

    monkeypatch.setattr(DynamixelBackend, "read", slow_read)
    if emulator_late:
        clock.at(STALL[0], lambda: emulator._late(0.004))
    setup = build_setup(cfg)
    return run(cfg, make_backend("dynamixel", cfg, setup, emulator.port), out, setup=setup, clock=clock, sleep=clock.sleep)


@pytest.mark.parametrize("emulator_late", [True, False])
def test_against_the_emulator_missed_deadlines_warn_and_say_whose_lateness(tmp_path, monkeypatch, emulator_late):
    cfg = parse_config(CFG)
    with simulated_bus(cfg, monkeypatch) as (clock, emulator):
        with pytest.warns(EmulatorLateWarning) as caught:
            out = _stalled_run(clock, emulator, cfg, tmp_path, monkeypatch, emulator_late)
    assert out.status == "completed_late" and out.trip is None, (out.status, out.trip)
    em = out.timing["emulator"]
    waived = em["missed_in_row_waived"]
    assert waived["times"] == 1 and STALL[0] <= waived["first_time"] < STALL[1] and waived["most_in_row"] >= 10, waived
    if emulator_late:
        assert em["late"] == 1 and em["worst_ms"] == pytest.approx(4.0, abs=1e-9), em
        why = r"the emulator fell behind \(machine busy: load \d+\.\d\d\): it ran more than 1 ms late once, by up to 4 ms"
    else:
        assert em["late"] == 0, em
        why = r"the controller's process ran late \(machine busy: load \d+\.\d\d\); the emulator kept up"
    assert re.fullmatch(why, waived["why"]), waived["why"]
    message = str(caught[0].message)
    assert re.match(r"10 or more deadlines were missed in a row once \(first at t = 0\.5\d\d s", message), message
    assert waived["why"] in message and "an arm trips here" in message, message
    assert re.search(why, out.timing["lateness"]) and "not the arm's lateness" in out.timing["lateness"], out.timing
    meta = load_log(tmp_path).meta
    assert meta["status"] == "completed_late" and meta["timing"]["emulator"]["missed_in_row_waived"] == waived


def test_against_servos_without_the_marker_the_same_stall_trips_as_before_and_the_emulator_on_trip_says_why(
        tmp_path, monkeypatch):
    """``identify=False`` (what a real arm looks like to the backend): the trip and its message as before
    this change; the emulator with ``missed_on_emulator = "trip"``: the same trip, the cause appended."""
    outcomes = {}
    for identify in (False, True):
        cfg = parse_config({**CFG, "supervisor": {**CFG["supervisor"], "missed_on_emulator": "trip"}})
        with simulated_bus(cfg, monkeypatch, identify=identify) as (clock, emulator):
            outcomes[identify] = _stalled_run(clock, emulator, cfg, tmp_path / str(identify), monkeypatch, True)
    arm, emu = outcomes[False], outcomes[True]
    for out in (arm, emu):
        assert out.status == "tripped" and out.trip.rule == "missed_deadlines", out.trip
        assert STALL[0] <= out.trip.time < STALL[1] and out.trip.value == 10, out.trip
    assert arm.trip.time == emu.trip.time
    assert arm.trip.detail == "10 deadlines missed in a row" and "emulator" not in arm.timing, arm.trip
    assert "pseudo-terminal" in arm.timing["lateness"] and "adaptarm's emulator" not in arm.timing["lateness"]
    assert re.fullmatch(r"10 deadlines missed in a row: the emulator fell behind \(machine busy: load \d+\.\d\d\): it ran "
                        r"more than 1 ms late once, by up to 4 ms", emu.trip.detail), emu.trip.detail


# -- the backend waits for a reply without spinning -----------------------------------------------

def test_the_backend_waits_for_a_late_reply_blocked_not_spinning(monkeypatch):
    """A reply 0.2 s late (a ``slow`` fault): the waiting port's thread uses a small part of that time
    on the processor, where the SDK's own loop polls the port without pause."""
    patient_sdk(monkeypatch)
    with BusEmulator(parse_config(CFG)) as emulator:
        port = waiting_port(sdk)(emulator.port)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = sdk.PacketHandler(2.0)
        emulator.inject("slow", 1, delay=0.2)
        wall, cpu = time.perf_counter(), time.thread_time()
        assert ph.ping(port, 1)[1] == sdk.COMM_SUCCESS
        wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
        port.closePort()
    assert wall >= 0.2 and cpu < 0.1 * wall, (wall, cpu)


# -- the README's two commands, paced ---------------------------------------------------------------

@pytest.mark.wallclock
def test_the_readme_dynamixel_flow_runs_to_its_end_beside_the_emulator(tmp_path):
    """``hw emulate`` and ``hw run --backend dynamixel`` in two processes, as the README gives them (3 s
    of the run).  Against the emulator missed deadlines never trip: the run completes, late or not, and
    a late one says whose lateness it was.  On a machine loaded beyond 1.5 times its cores the
    controller's process can be kept off the processor for longer than the servos' 20 ms Bus Watchdog:
    then (only then) a watchdog trip is accepted, if it says it is this machine's lateness.  With 30 %
    or more of its deadlines missed the law runs at a fraction of its rate and can lose the arm (seen at
    a load of 4: the arm driven against its friction at 67 deg): then a rule of the arm's motion may
    stop it, as in tests/test_dynamixel.py."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    emulate = subprocess.Popen([sys.executable, "-m", "adaptarm", "hw", "emulate", "examples/dynamixel-2dof.toml"],
                               cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = emulate.stdout.readline().strip()
        assert re.fullmatch(r"/dev/(pts/\d+|ttys\d+)", port), (port, emulate.stderr.read() if emulate.poll() else "")
        ran = subprocess.run([sys.executable, "-m", "adaptarm", "hw", "run", "examples/dynamixel-2dof.toml", "--backend",
                              "dynamixel", "--port", port, "--duration", "3", "--json", "--out", str(tmp_path / "log")],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    finally:
        emulate.send_signal(signal.SIGTERM)
        emulate.wait(timeout=60)
    outcome = json.loads(ran.stdout)
    timing, trip = outcome["timing"], outcome["trip"]
    assert timing["emulator"]["late"] is not None, timing  # identified, and it reported
    assert trip is None or trip["rule"] != "missed_deadlines", trip
    if ran.returncode == 4:
        assert outcome["status"] == "completed_late" and "late: " in ran.stderr, ran.stderr
        assert "adaptarm's emulator" in timing["lateness"], timing["lateness"]
    elif ran.returncode == 1 and trip["rule"] in ("position_limit", "speed_limit", "frozen_reading"):
        assert timing["missed_fraction"] >= 0.3, (trip, timing)
    elif ran.returncode == 1 and load_factor() > 1.5:
        assert trip["rule"] == "communication" and "Bus Watchdog expired" in trip["detail"], trip
        assert "the bus is adaptarm's emulator: this machine's lateness" in trip["detail"], trip
    else:
        assert ran.returncode == 0 and outcome["status"] == "completed", (ran.returncode, outcome, ran.stderr[-2000:])
    assert outcome["stop_errors"] == [] and np.isfinite(timing["missed_fraction"])
