"""A Dynamixel bus emulator on a pseudo-terminal: XM540 servos answering Protocol 2.0, moved by
adaptarm's plant model in real time (from the moment a servo first drives: an arm at rest until then).

It opens a pseudo-terminal, answers ping, read, write, sync read and sync write (with CRC) for the
configured servos from their control tables, and advances the scenario's plant (the simulated arm of
:class:`~adaptarm.hardware.backends.SimBackend`: QArm links, friction, rotor inertia, motor with
back-EMF) with the wall clock, driven by each servo's Goal PWM while its torque is on and it is in PWM
mode.  Faults can be injected (:meth:`BusEmulator.inject`): no reply, corrupted CRC, frozen position,
a hardware-error bit (overload, overheating: the servo also drops its torque, as a real one does),
slow replies.  ``adaptarm hw emulate CONFIG`` runs it in the foreground and prints the port.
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


class Servo:
    """One XM540-W270's control table."""

    def __init__(self, dxl_id: int) -> None:
        self.table = bytearray(256)
        self.set(P.MODEL_NUMBER, P.XM540_W270)
        self.set(P.FIRMWARE_VERSION, 46)
        self.set(P.ID, dxl_id)
        self.set(P.OPERATING_MODE, 3)  # factory default: position control
        self.set(P.PWM_LIMIT, P.PWM_FULL)
        self.set(P.PRESENT_TEMPERATURE, 30)
        self.id = dxl_id
        self.silent = False
        self.bad_crc = False
        self.delay = 0.0

    def get(self, field: tuple[int, int], signed: bool = False) -> int:
        addr, size = field
        value = int.from_bytes(self.table[addr:addr + size], "little")
        return P.signed(value, size) if signed else value

    def set(self, field: tuple[int, int], value: int) -> None:
        addr, size = field
        self.table[addr:addr + size] = P.to_bytes(value, size)

    @property
    def driving(self) -> bool:
        return self.get(P.TORQUE_ENABLE) == 1 and self.get(P.OPERATING_MODE) == P.MODE_PWM

    def write(self, addr: int, data: bytes) -> int:
        """Apply a write; returns the status error (0: accepted)."""
        if addr + len(data) > len(self.table):
            return P.ERR_DATA_RANGE
        eeprom = addr < P.TORQUE_ENABLE[0]
        if eeprom and self.get(P.TORQUE_ENABLE) == 1:
            return P.ERR_ACCESS  # EEPROM (operating mode, limits) only with the torque off
        if addr <= P.GOAL_PWM[0] < addr + len(data):
            start = P.GOAL_PWM[0] - addr
            goal = P.signed(int.from_bytes(data[start:start + 2], "little"), 2)
            if abs(goal) > self.get(P.PWM_LIMIT):
                return P.ERR_DATA_RANGE
        if addr == P.TORQUE_ENABLE[0] and data[0] == 1 and self.get(P.HARDWARE_ERROR_STATUS):
            return P.ERR_ACCESS  # a servo in a hardware-error state refuses torque until rebooted
        self.table[addr:addr + len(data)] = data
        return 0


class BusEmulator:
    """The servos of ``config`` on a pseudo-terminal (``port``), moved by the plant in real time."""

    def __init__(self, config: HwConfig, *, step: float = 0.001) -> None:
        from .backends import SimBackend
        from .runner import build_setup

        dxl = config.dynamixel
        cfg = config.model_copy(update={"settings": {**config.settings, "rate_hz": 1.0 / step}})
        self.setup = build_setup(cfg)
        self.plant = SimBackend(self.setup)
        self.joints = [list(ids) for ids in dxl.ids]
        self.directions = np.asarray(dxl.directions, float)
        self.offsets = np.asarray(dxl.offsets, float)
        self.gear = np.asarray(dxl.gear, float)
        self.servos = {i: Servo(i) for ids in self.joints for i in ids}
        self.step = step
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.frozen: set[int] = set()
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.master, self.slave = master, slave
        self.port = os.ttyname(slave)
        self.thread: threading.Thread | None = None
        self.requests = 0

    # -- physics ---------------------------------------------------------------------------------
    def _duty(self) -> np.ndarray:
        duty = np.zeros(len(self.joints))
        for j, ids in enumerate(self.joints):
            lead = self.servos[ids[0]]
            if lead.driving:
                duty[j] = self.directions[j] * lead.get(P.GOAL_PWM, signed=True) / P.PWM_FULL
        return duty

    def _advance(self) -> None:
        """Step the plant to the wall clock (whole steps), then refresh the present values.  While no
        servo drives (all torque off or not in PWM mode) the arm rests where it is and the plant's
        clock waits: the emulated arm starts moving when the controller takes it."""
        now = time.perf_counter()
        if not any(s.driving for s in self.servos.values()):
            self.t0 = now - (self.plant.k - 1) * self.step
        due = int((now - self.t0) / self.step)
        while self.plant.k <= due:
            self.plant.write(self._duty())
            self.reading = self.plant.read()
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
                s.set(P.PRESENT_PWM, s.get(P.GOAL_PWM, signed=True) if s.driving else 0)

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
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                break
            for item in reader.feed(data):
                with self.lock:
                    self.requests += 1
                    self._advance()
                    if isinstance(item, tuple):  # a corrupted instruction packet
                        s = self.servos.get(item[0])
                        reply = self._status(s, error=P.ERR_CRC) if s is not None else b""
                    else:
                        reply = self._answer(item)
                if reply:
                    os.write(self.master, reply)

    def start(self) -> BusEmulator:
        """Load the plant (and its compiled code) first, so that the bus answers from the first packet."""
        self.plant.open()
        self.reading = self.plant.read()
        self.t0 = time.perf_counter()
        self.thread = threading.Thread(target=self.serve, name="dxl-emulator", daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self.thread is not None:
            self.thread.join(timeout=2)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def state(self) -> dict[str, Any]:
        """What the servos hold now (tests: zero PWM and torque off after a trip)."""
        with self.lock:
            return {i: {"torque": s.get(P.TORQUE_ENABLE), "goal_pwm": s.get(P.GOAL_PWM, signed=True),
                        "mode": s.get(P.OPERATING_MODE), "error": s.get(P.HARDWARE_ERROR_STATUS)}
                    for i, s in self.servos.items()}

    def __enter__(self) -> BusEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
