"""A Dynamixel bus emulator on a pseudo-terminal: XM540 servos answering Protocol 2.0, moved by
adaptarm's plant model in real time.

It opens a pseudo-terminal and runs two threads.  The bus thread answers ping, read, write, sync read
and sync write (with CRC) for the configured servos from their control tables, at once: it waits on
the physics only for the lock around a table update.  The plant thread advances the scenario's plant (the simulated arm of
:class:`~adaptarm.hardware.backends.SimBackend`: QArm links, friction, rotor inertia, motor with
back-EMF) with the wall clock in whole steps, whether or not requests arrive, driven by each servo's
Goal PWM while its torque is on, it is in PWM mode and its Bus Watchdog has not expired; the arm rests
where it is while every servo's torque is off (held by its gears: before the controller takes it,
and after it lets go).  On a simulated clock (``lockstep``, for tests) there is no plant thread: the
bus thread brings the plant to the clock's time as each packet arrives, so what the servos do depends
on the clock alone.

The Bus Watchdog (address 98) behaves as the e-manual describes: armed (1..127, 20 ms units) and with
its torque on, a servo that receives no instruction packet for longer than that stops, the register
reads -1 and the goal values become read-only (a write is answered with a Data Range Error) until 0 is
written.  The plant applies zero PWM from the first step that starts at or after the expiry, whenever
the plant thread happens to notice it, so a dead controller's servos stop within the watchdog time
plus one step however loaded the machine is.

Faults can be injected (:meth:`BusEmulator.inject`): no reply, corrupted CRC, frozen position,
a hardware-error bit (overload, overheating: the servo also drops its torque, as a real one does),
slow replies.  ``adaptarm hw emulate CONFIG`` runs it in the foreground and prints the port.

The plant steps that are due run in one compiled call without the GIL
(:meth:`~adaptarm.hardware.backends.SimBackend.advance_many`).  The emulator identifies itself (Model
Information reads "AEMU") and counts the times it ran more than :data:`LATE` late in its servos'
reserved bytes 14-19, so that a runner can tell its lateness (this machine's) from an arm's.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from typing import Any

import numpy as np

from . import dxl_protocol as P
from .config import HwConfig

FAULTS = ("no_reply", "bad_crc", "frozen", "overload", "overheating", "slow", "clear")
# the goal values a watchdog expiry makes read-only: Goal PWM, Goal Current, Goal Velocity, Goal Position
GOALS = (P.GOAL_PWM, (102, 2), (104, 4), (116, 4))
MAX_CATCH_UP = 20  # plant steps per pass of the plant thread before it publishes and looks again
# [s] the emulator counts itself late when its plant thread wakes this long after it was due, or a reply
# goes out this long after its request was read (half a 500 Hz control period)
LATE = 0.001
# [s] the switch interval ``hw emulate`` gives its process (CPython's default is 5 ms): a thread that
# wants the GIL (the bus thread, with a request to answer) waits at most about this long for it
SWITCH_INTERVAL = 0.0002


class Servo:
    """One XM540-W270's control table."""

    def __init__(self, dxl_id: int, marker: bool = True) -> None:
        self.table = bytearray(256)
        self.set(P.MODEL_NUMBER, P.XM540_W270)
        if marker:  # adaptarm's emulator (dxl_protocol.EMULATOR_MARKER): its lateness is this machine's, not an arm's
            self.set(P.MODEL_INFORMATION, P.EMULATOR_MARKER)
        self.set(P.FIRMWARE_VERSION, 46)
        self.set(P.ID, dxl_id)
        self.set(P.OPERATING_MODE, 3)  # factory default: position control
        self.set(P.PWM_LIMIT, P.PWM_FULL)
        self.set(P.PRESENT_TEMPERATURE, 30)
        self.id = dxl_id
        self.silent = False
        self.bad_crc = False
        self.delay = 0.0
        self.heard = 0.0  # when the servo last received an instruction packet [s, the emulator's clock]
        self.expired_at: float | None = None  # when its Bus Watchdog expired (None: it has not)

    def get(self, field: tuple[int, int], signed: bool = False) -> int:
        addr, size = field
        value = int.from_bytes(self.table[addr:addr + size], "little")
        return P.signed(value, size) if signed else value

    def set(self, field: tuple[int, int], value: int) -> None:
        addr, size = field
        self.table[addr:addr + size] = P.to_bytes(value, size)

    @property
    def powered(self) -> bool:
        """Torque on in PWM mode: the motor is driven (at zero PWM after a watchdog expiry)."""
        return self.get(P.TORQUE_ENABLE) == 1 and self.get(P.OPERATING_MODE) == P.MODE_PWM

    @property
    def driving(self) -> bool:
        """Applying its Goal PWM: powered, and its Bus Watchdog has not expired."""
        return self.powered and self.expired_at is None

    def watch(self, now: float) -> None:
        """Expire the Bus Watchdog if the servo, torque on, has heard nothing for longer than it."""
        units = self.get(P.BUS_WATCHDOG)
        if self.expired_at is None and 1 <= units <= P.WATCHDOG_MAX and self.get(P.TORQUE_ENABLE) == 1:
            limit = self.heard + units * P.WATCHDOG_UNIT
            if now > limit:
                self.expired_at = limit
                self.set(P.BUS_WATCHDOG, P.WATCHDOG_EXPIRED)

    def write(self, addr: int, data: bytes) -> int:
        """Apply a write; returns the status error (0: accepted)."""
        if addr + len(data) > len(self.table):
            return P.ERR_DATA_RANGE
        eeprom = addr < P.TORQUE_ENABLE[0]
        if eeprom and self.get(P.TORQUE_ENABLE) == 1:
            return P.ERR_ACCESS  # EEPROM (operating mode, limits) only with the torque off
        if addr <= P.BUS_WATCHDOG[0] < addr + len(data):
            value = data[P.BUS_WATCHDOG[0] - addr]
            if value > P.WATCHDOG_MAX or (self.expired_at is not None and value != 0):
                return P.ERR_DATA_RANGE  # 0 clears an expiry; nothing else is accepted meanwhile
        if self.expired_at is not None and any(addr < a + n and a < addr + len(data) for a, n in GOALS):
            return P.ERR_DATA_RANGE  # goal values are read-only after a watchdog expiry
        if addr <= P.GOAL_PWM[0] < addr + len(data):
            start = P.GOAL_PWM[0] - addr
            goal = P.signed(int.from_bytes(data[start:start + 2], "little"), 2)
            if abs(goal) > self.get(P.PWM_LIMIT):
                return P.ERR_DATA_RANGE
        if addr == P.TORQUE_ENABLE[0] and data[0] == 1 and self.get(P.HARDWARE_ERROR_STATUS):
            return P.ERR_ACCESS  # a servo in a hardware-error state refuses torque until rebooted
        self.table[addr:addr + len(data)] = data
        if addr <= P.BUS_WATCHDOG[0] < addr + len(data) and self.get(P.BUS_WATCHDOG) == 0:
            self.expired_at = None
        return 0


class BusEmulator:
    """The servos of ``config`` on a pseudo-terminal (``port``), moved by the plant in real time.

    Parameters
    ----------
    config : the run's configuration (its ``[dynamixel]`` servos, its scenario's plant).
    step : the plant's step [s].
    clock : the emulator's time (seconds, monotonic): the wall clock by default.
    lockstep : no plant thread: the plant is brought to the clock's time (every step due, the Bus
        Watchdogs checked at that time first) in the bus thread as each packet arrives, and in
        :meth:`state` and :meth:`joints_state`.  For a simulated clock that a test drives, which does
        not move by itself: what the servos do between two packets is then decided by the clock alone,
        not by when a thread happened to run.  With the wall clock, answers would wait on the physics.
    sleep : what the plant thread sleeps with (a test's fake clock: a late wake-up is that clock moved on).
    identify : the servos' Model Information reads :data:`~.dxl_protocol.EMULATOR_MARKER`, so that the
        ``dynamixel`` backend knows it drives this emulator (True; False: plain servos, as a real arm).

    The emulator counts the times it ran late itself (:data:`LATE`: its plant thread woke late, or a
    reply went out late), whatever the cause (a busy machine, the GIL): ``late_count`` and
    ``worst_late`` [s], also in every servo's reserved bytes 14-19 (:data:`~.dxl_protocol.EMULATOR_LATE_COUNT`).
    """

    def __init__(self, config: HwConfig, *, step: float = 0.001, clock: Any = time.perf_counter,
                 lockstep: bool = False, identify: bool = True, sleep: Any = time.sleep) -> None:
        from .backends import SimBackend
        from .runner import build_setup

        dxl = config.dynamixel
        cfg = config.model_copy(update={"settings": {**config.settings, "rate_hz": 1.0 / step}})
        self.setup = build_setup(cfg)
        self.plant = SimBackend(self.setup, record=False)  # it steps for as long as it runs: keep no history
        self.joints = [list(ids) for ids in dxl.ids]
        self.directions = np.asarray(dxl.directions, float)
        self.offsets = np.asarray(dxl.offsets, float)
        self.gear = np.asarray(dxl.gear, float)
        self.identify = bool(identify)
        self.servos = {i: Servo(i, marker=self.identify) for ids in self.joints for i in ids}
        self.step = step
        self.clock = clock
        self.sleep = sleep
        self.lockstep = bool(lockstep)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.frozen: set[int] = set()
        n = len(self.joints)
        # per joint: the end of the last plant step that applied a non-zero duty [s, the clock's time]
        self.driven_until = np.full(n, -np.inf)
        self.plant_thread: threading.Thread | None = None
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.master, self.slave = master, slave
        self.port = os.ttyname(slave)
        self.thread: threading.Thread | None = None
        self.requests = 0
        self.handled = 0  # bytes read from the port and answered (settle)
        self.late_count = 0  # the times the emulator ran late by more than LATE (since it started)
        self.worst_late = 0.0  # [s] the most it was late

    # -- physics ---------------------------------------------------------------------------------
    def _duty(self) -> tuple[np.ndarray, np.ndarray]:
        """Each joint's commanded duty (its lead servo's Goal PWM while powered) and the time from which
        it is zero because the lead's Bus Watchdog expired (inf: not expired)."""
        n = len(self.joints)
        duty, cut = np.zeros(n), np.full(n, np.inf)
        for j, ids in enumerate(self.joints):
            lead = self.servos[ids[0]]
            if lead.powered:
                duty[j] = self.directions[j] * lead.get(P.GOAL_PWM, signed=True) / P.PWM_FULL
                if lead.expired_at is not None:
                    cut[j] = lead.expired_at
        return duty, cut

    def _watch(self, now: float) -> None:
        for s in self.servos.values():
            s.watch(now)

    def _plant_pass(self) -> None:
        """Advance the plant to the clock (at most MAX_CATCH_UP steps), then publish the present values.
        While no servo is powered the arm rests where it is and the plant's clock waits."""
        pending = bool(select.select([self.master], [], [], 0)[0])
        with self.lock:
            now = self.clock()
            if not pending:  # bytes not yet read may be an instruction that arrived in time: the bus decides
                self._watch(now)
            due, duty, cut, t0 = self._due(now, MAX_CATCH_UP)
        reading = self._steps(due, duty, cut, t0)  # outside the lock: the bus answers meanwhile
        if reading is not None:
            with self.lock:
                self.reading = reading
                self._publish()

    def _due(self, now: float, cap: int | None) -> tuple[int, np.ndarray, np.ndarray, float]:
        """The last plant step due at ``now`` (at most ``cap`` more; None: all), the duty and its cut-off
        times, and the plant's start on the clock (the lock held).  While no servo is powered the arm
        rests where it is and the plant's clock waits."""
        if not any(s.powered for s in self.servos.values()):
            self.t0 = now - (self.plant.k - 1) * self.step
        due = int((now - self.t0) / self.step)
        if cap is not None:
            due = min(due, self.plant.k - 1 + cap)
        duty, cut = self._duty()
        return due, duty, cut, self.t0

    def _steps(self, due: int, duty: np.ndarray, cut: np.ndarray, t0: float) -> Any:
        """Plant steps up to step ``due`` under ``duty`` (zero from each joint's cut-off); the last
        reading, or None when no step was due.  The steps run in one call (compiled, without the GIL,
        on the compiled engine: :meth:`~.backends.SimBackend.advance_many`), so the bus thread answers
        meanwhile."""
        k = np.arange(self.plant.k, due + 1)
        if k.size == 0:
            return None
        start = t0 + (k - 1) * self.step  # each step's start on the clock
        applied = np.where(start[:, None] >= cut, 0.0, duty)
        reading = self.plant.advance_many(applied)
        driven = applied != 0.0
        last = k.size - 1 - np.argmax(driven[::-1], axis=0)  # each joint's last driven step
        self.driven_until = np.where(driven.any(axis=0), start[last] + self.step, self.driven_until)
        return reading

    def _catch_up(self, now: float) -> None:
        """Lockstep: the Bus Watchdogs checked at ``now``, then the plant brought to ``now`` (every step
        due) and the present values published (the lock held)."""
        if not self.lockstep:
            return
        self._watch(now)
        reading = self._steps(*self._due(now, None))
        if reading is not None:
            self.reading = reading
            self._publish()

    def _publish(self) -> None:
        """The present values of every servo from the plant's last reading (the lock held)."""
        r = self.reading
        for j, ids in enumerate(self.joints):
            d = self.directions[j]
            for i in ids:
                s = self.servos[i]
                if i in self.frozen:  # a stale read-out: every present value stays as it was
                    continue
                g = self.gear[j]
                s.set(P.PRESENT_POSITION, int(round((d * g * r.q[j] + self.offsets[j]) / P.POSITION_UNIT)))
                s.set(P.PRESENT_VELOCITY, int(round(d * g * r.dq[j] / P.VELOCITY_UNIT)))
                share = r.current[j] / len(ids)
                s.set(P.PRESENT_CURRENT, int(round(d * share / P.CURRENT_UNIT)))
        self._present_pwm()

    def _present_pwm(self) -> None:
        for i, s in self.servos.items():
            if i not in self.frozen:
                s.set(P.PRESENT_PWM, s.get(P.GOAL_PWM, signed=True) if s.driving else 0)

    def _run_plant(self) -> None:
        while not self._stop.is_set():
            self._plant_pass()
            left = self.t0 + self.plant.k * self.step - self.clock()  # when the next step is due
            nap = min(max(left, 0.0002), 0.01)
            due = self.clock() + nap
            self.sleep(nap)
            self._late(self.clock() - due)  # the process (or this thread) was not run in time

    def _late(self, seconds: float) -> None:
        """Count ``seconds`` of the emulator's own lateness if it exceeds :data:`LATE`, and show the count
        in every servo's reserved bytes (read by the ``dynamixel`` backend once it saw the marker)."""
        if not seconds > LATE:
            return
        with self.lock:
            self.late_count += 1
            self.worst_late = max(self.worst_late, float(seconds))
            units = min(round(seconds / P.EMULATOR_LATE_UNIT), 0xFFFF)
            for s in self.servos.values():
                s.set(P.EMULATOR_LATE_COUNT, min(s.get(P.EMULATOR_LATE_COUNT) + 1, 0xFFFFFFFF))
                s.set(P.EMULATOR_WORST_LATE, max(s.get(P.EMULATOR_WORST_LATE), units))

    # -- faults ----------------------------------------------------------------------------------
    def inject(self, kind: str, dxl_id: int, *, delay: float = 0.01) -> None:
        """``no_reply``, ``bad_crc``, ``frozen``, ``overload``, ``overheating``, ``slow`` (``delay`` s), or
        ``clear`` (all faults of that servo off)."""
        with self.lock:
            s = self.servos[dxl_id]
            if kind == "no_reply":
                s.silent = True
            elif kind == "bad_crc":
                s.bad_crc = True
            elif kind == "frozen":
                self.frozen.add(dxl_id)
            elif kind in ("overload", "overheating"):
                s.set(P.HARDWARE_ERROR_STATUS, P.HW_OVERLOAD if kind == "overload" else P.HW_OVERHEATING)
                s.set(P.TORQUE_ENABLE, 0)  # the servo's own protection
            elif kind == "slow":
                s.delay = float(delay)
            elif kind == "clear":
                s.silent = s.bad_crc = False
                s.delay = 0.0
                self.frozen.discard(dxl_id)
            else:
                raise ValueError(f"unknown fault {kind!r}")

    # -- the bus ---------------------------------------------------------------------------------
    def _status(self, s: Servo, params: bytes = b"", error: int = 0) -> bytes:
        if s.silent:
            return b""
        if s.get(P.HARDWARE_ERROR_STATUS):
            error |= P.ERR_ALERT
        pkt = P.packet(s.id, P.INST_STATUS, params, error=error)
        if s.bad_crc:
            pkt = pkt[:-1] + bytes([pkt[-1] ^ 0xFF])
        if s.delay:
            time.sleep(s.delay)
        return pkt

    def _hear(self, ins: P.Instruction, now: float) -> None:
        """The servos an instruction packet addresses (by ID, broadcast, or in a sync list) heard it."""
        if ins.instruction in (P.INST_SYNC_WRITE, P.INST_SYNC_READ):
            if ins.instruction == P.INST_SYNC_READ:
                ids = ins.params[4:]
            else:
                size = int.from_bytes(ins.params[2:4], "little")
                ids = ins.params[4::size + 1]
        else:
            ids = bytes(self.servos) if ins.dxl_id == P.BROADCAST_ID else bytes([ins.dxl_id])
        for i in ids:
            s = self.servos.get(i)
            if s is not None:
                s.heard = now

    def _answer(self, ins: P.Instruction) -> bytes:
        out = bytearray()
        if ins.instruction == P.INST_SYNC_WRITE:
            addr, size = int.from_bytes(ins.params[0:2], "little"), int.from_bytes(ins.params[2:4], "little")
            data = ins.params[4:]
            for k in range(0, len(data), size + 1):
                s = self.servos.get(data[k])
                if s is not None:  # a servo that does not reply still receives (a broken return line)
                    s.write(addr, bytes(data[k + 1:k + 1 + size]))
            return b""
        if ins.instruction == P.INST_SYNC_READ:
            addr, size = int.from_bytes(ins.params[0:2], "little"), int.from_bytes(ins.params[2:4], "little")
            for i in ins.params[4:]:
                s = self.servos.get(i)
                if s is not None:
                    out += self._status(s, bytes(s.table[addr:addr + size]))
            return bytes(out)
        targets = list(self.servos.values()) if ins.dxl_id == P.BROADCAST_ID else (
            [self.servos[ins.dxl_id]] if ins.dxl_id in self.servos else [])
        for s in targets:
            if ins.instruction == P.INST_PING:
                out += self._status(s, P.to_bytes(P.XM540_W270, 2) + bytes([46]))
            elif ins.instruction == P.INST_READ:
                addr, size = int.from_bytes(ins.params[0:2], "little"), int.from_bytes(ins.params[2:4], "little")
                out += self._status(s, bytes(s.table[addr:addr + size]))
            elif ins.instruction == P.INST_WRITE:
                err = s.write(int.from_bytes(ins.params[0:2], "little"), bytes(ins.params[2:]))
                if ins.dxl_id != P.BROADCAST_ID:
                    out += self._status(s, error=err)
            elif ins.dxl_id != P.BROADCAST_ID:
                out += self._status(s, error=P.ERR_INSTRUCTION)
        return bytes(out)

    def serve(self) -> None:
        """Answer the bus until :meth:`stop` (run in a thread by :meth:`start`)."""
        reader = P.PacketReader()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                reader.buf.clear()  # a packet cut short (its sender died mid-write) is dropped after 50 ms of silence
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                break
            arrived = self.clock()  # as close to the bytes' arrival as the emulator sees it
            for item in reader.feed(data):
                deliberate = False  # a slow fault's delay is the fault, not the emulator's lateness
                with self.lock:
                    self.requests += 1
                    self._catch_up(arrived)  # lockstep: what happened on the simulated clock before it arrived
                    if isinstance(item, tuple):  # a damaged packet: not an instruction
                        self._watch(arrived)
                        s = self.servos.get(item[0])
                        reply = self._status(s, error=P.ERR_CRC) if s is not None and item[1] == "crc" else b""
                    else:
                        self._hear(item, arrived)  # heard first: it arrived before the emulator looked
                        self._watch(arrived)
                        self._present_pwm()
                        deliberate = any(s.delay for s in self.servos.values())
                        reply = self._answer(item)
                        self._present_pwm()
                if reply:
                    os.write(self.master, reply)
                    if not (deliberate or self.lockstep):  # lockstep: the simulated clock does not move here
                        self._late(self.clock() - arrived)
            self.handled += len(data)

    def settle(self, sent: int, timeout: float = 30.0) -> None:
        """Wait until the bus has read and answered ``sent`` bytes since it started: a test that counts
        what it writes calls this before its simulated clock moves on, so that each packet is handled
        at the simulated time it was sent, not when the bus thread happened to run.  Raises
        TimeoutError after ``timeout`` seconds of the wall clock (the bus thread is stuck or gone)."""
        end = time.monotonic() + timeout
        while self.handled < sent:
            if time.monotonic() > end or self.thread is None or not self.thread.is_alive():
                raise TimeoutError(f"the bus handled {self.handled} of the {sent} bytes sent to it")
            time.sleep(0.0001)

    def start(self) -> BusEmulator:
        """Load the plant (and its compiled code) first, so that the bus answers from the first packet."""
        self.plant.open()
        self.reading = self.plant.read()
        self.plant.prepare_advance()  # compiled now, not in the plant thread's first pass
        self._publish()
        self.t0 = self.clock()
        for s in self.servos.values():
            s.heard = self.t0
        if not self.lockstep:  # lockstep: the bus thread moves the plant (_catch_up)
            self.plant_thread = threading.Thread(target=self._run_plant, name="dxl-emulator-plant", daemon=True)
            self.plant_thread.start()
        self.thread = threading.Thread(target=self.serve, name="dxl-emulator", daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for thread in (self.thread, self.plant_thread):
            if thread is not None:
                thread.join(timeout=2)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def state(self) -> dict[str, Any]:
        """What the servos hold now (tests: zero PWM and torque off after a trip; the watchdog)."""
        with self.lock:
            now = self.clock()
            self._catch_up(now)
            self._watch(now)
            self._present_pwm()
            return {i: {"torque": s.get(P.TORQUE_ENABLE), "goal_pwm": s.get(P.GOAL_PWM, signed=True),
                        "mode": s.get(P.OPERATING_MODE), "error": s.get(P.HARDWARE_ERROR_STATUS),
                        "watchdog": s.get(P.BUS_WATCHDOG, signed=True), "driving": s.driving,
                        "heard": s.heard, "expired_at": s.expired_at}
                    for i, s in self.servos.items()}

    def joints_state(self) -> dict[str, np.ndarray]:
        """The emulated arm now: angles and speeds [rad, rad/s] and, per joint, the end of the last plant
        step that applied a non-zero duty [s, the emulator's clock]."""
        with self.lock:
            self._catch_up(self.clock())
            r = self.reading
            return {"q": np.array(r.q), "dq": np.array(r.dq), "driven_until": self.driven_until.copy()}

    def __enter__(self) -> BusEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
