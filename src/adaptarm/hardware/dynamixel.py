"""The ``dynamixel`` backend: ROBOTIS servos in PWM control mode through ``dynamixel-sdk`` (Protocol 2.0).

Open: ping every servo (model number), torque off, Bus Watchdog 0 (clears an expiry left by an
earlier run), Operating Mode 16 (PWM), PWM Limit from the supervisor's cap, Goal PWM 0, torque on;
then the Bus Watchdog (address 98) of every servo is armed, so that a controller that dies or freezes
leaves no servo driving for longer than the watchdog time.  Each cycle: one sync read of Present
PWM .. Present Temperature (addresses 124-146) from every servo, with its status error byte (the
alert bit makes the backend read Hardware Error Status, address 70; a servo that applies no PWM
while it was commanded some has its Bus Watchdog read: an expiry is an error), and one sync write of
Goal PWM (address 100, 885 = full duty).  Stop: Goal PWM 0 on every servo (one sync write), then on
each servo Torque Enable 0, Bus Watchdog 0 and Goal PWM 0 (torque off first: a servo whose watchdog
expired refuses goal values until it is cleared).  Angles, speeds and currents are
converted with each joint's direction, offset and gear ratio (servo turns per joint turn); a joint driven by several servos (the QArm
shoulder) sends them the same duty and reads its angle from the first.

At open, the first servo's Model Information (address 2) tells adaptarm's bus emulator
(:data:`~.dxl_protocol.EMULATOR_MARKER`) from servos: only then does the backend clear and read the
emulator's own lateness count (:meth:`DynamixelBackend.emulator_report`), so that the runner can say
whose lateness a late run's was.  The backend waits for a reply blocked on the port (``select``), not
in the SDK's busy loop, leaving the processor to the rest of the machine (the emulator, on this one).
"""

from __future__ import annotations

import math
import os
import select
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..errors import ParameterError
from . import dxl_protocol as P
from .backends import Backend, BackendError, Reading, WatchdogExpired
from .config import DynamixelConfig

SPAN = (P.PRESENT_PWM[0], P.PRESENT_TEMPERATURE[0] + 1 - P.PRESENT_PWM[0])  # 124, 23 bytes


def _sdk() -> Any:
    try:
        import dynamixel_sdk
    except ImportError:
        raise ParameterError("--backend", "the dynamixel backend needs ROBOTIS' dynamixel-sdk: "
                                          "pip install 'adaptarm[dynamixel]'") from None
    return dynamixel_sdk


_WAITING_PORTS: dict[type, type] = {}


def waiting_port(sdk: Any) -> type:
    """The SDK's ``PortHandler`` whose ``readPort`` first waits (``select``, up to the packet's timeout)
    for bytes when none have arrived, instead of returning at once: the SDK's reply loop calls it until
    the reply is complete, so it no longer spins a processor that the machine's other work (an emulator
    on the same machine above all) needs meanwhile.  What it reads, and its timeouts, are the SDK's."""
    base = sdk.PortHandler
    if base not in _WAITING_PORTS:

        class WaitingPortHandler(base):  # type: ignore[misc, valid-type]
            def readPort(self, length: int) -> Any:  # noqa: N802 - the SDK's name
                serial = getattr(self, "ser", None)
                fileno = getattr(serial, "fileno", None)
                if fileno is not None and getattr(self, "packet_timeout", 0) > 0:
                    left_ms = self.packet_timeout - self.getTimeSinceStart()
                    if left_ms > 0:
                        try:  # returns at once when bytes are there
                            select.select([fileno()], [], [], min(left_ms, 1000.0) / 1000.0)
                        except (OSError, ValueError):  # a port gone: the SDK's read says so
                            pass
                return super().readPort(length)

        _WAITING_PORTS[base] = WaitingPortHandler
    return _WAITING_PORTS[base]


def bus_watchdog_units(setting: int | str, period: float) -> int:
    """The Bus Watchdog register value (20 ms units, 0: off) for ``setting`` (``dynamixel.bus_watchdog_ms``)
    at the control ``period`` [s].  It must span at least two periods, or a servo would stop between
    two ordinary cycles: refused, naming the setting."""
    if setting == "off":
        return 0
    if setting == "auto":  # capped at the register's largest: still refused below if under two periods
        units = min(P.WATCHDOG_MAX, max(1, math.ceil(5.0 * period / P.WATCHDOG_UNIT - 1e-9)))
    else:
        units = int(setting) // 20
    if units > P.WATCHDOG_MAX or units * P.WATCHDOG_UNIT < 2.0 * period:
        raise ParameterError("dynamixel.bus_watchdog_ms", f"the Bus Watchdog (at most {P.WATCHDOG_MAX * 20} ms) must "
                                                          f"span at least two control periods ({2e3 * period:g} ms); "
                                                          "raise settings.rate_hz or set it to \"off\"")
    return units


class DynamixelBackend(Backend):
    name = "dynamixel"

    def __init__(self, config: DynamixelConfig, pwm_cap: float, port: str | None = None,
                 period: float = 0.002) -> None:
        self.sdk = _sdk()
        self.cfg = config
        self.port_name = port or config.port
        self.joints = [list(ids) for ids in config.ids]
        self.ids = [i for ids in self.joints for i in ids]
        self.n_joints = len(self.joints)
        self.dirs = np.asarray(config.directions, float)
        self.offsets = np.asarray(config.offsets, float)
        self.gear = np.asarray(config.gear, float)
        self.pwm_limit = int(round(pwm_cap * P.PWM_FULL))
        self.watchdog_units = bus_watchdog_units(config.bus_watchdog_ms, period)
        self.commanded = np.zeros(len(self.joints), dtype=int)  # the raw Goal PWM last sent, per joint
        self.port: Any = None
        self.is_open = False
        self.stop_failures: list[str] = []
        self.emulator = False  # the bus is adaptarm's emulator (its marker, read at open)

    def _check(self, result: int, error: int, dxl_id: int, what: str) -> None:
        if result != self.sdk.COMM_SUCCESS:
            raise BackendError(f"servo {dxl_id}, {what}: {self.ph.getTxRxResult(result)}")
        if error & 0x7F:
            raise BackendError(f"servo {dxl_id}, {what}: {self.ph.getRxPacketError(error)}")

    def open(self) -> None:
        sdk = self.sdk
        self.port = waiting_port(sdk)(self.port_name)
        try:
            opened = self.port.openPort()
        except Exception as exc:  # pyserial raises for a missing device
            raise BackendError(f"cannot open {self.port_name}: {exc}") from None
        if not opened or not self.port.setBaudRate(self.cfg.baudrate):
            self.port.closePort()
            raise BackendError(f"cannot open {self.port_name} at {self.cfg.baudrate} baud")
        self.is_open = True
        serial = getattr(self.port, "ser", None)
        if serial is not None:  # replies meant for an earlier process (killed mid-exchange) must not be read as ours
            serial.reset_input_buffer()
        self.ph = sdk.PacketHandler(2.0)
        self.writer = sdk.GroupSyncWrite(self.port, self.ph, *P.GOAL_PWM)
        for i in self.ids:
            model, result, error = self.ph.ping(self.port, i)
            self._check(result, error, i, "ping")
            if model != P.XM540_W270:
                pass  # other X-series models share these addresses; the model is recorded in describe()
            self._write(i, P.TORQUE_ENABLE, 0)
            if i == self.ids[0]:
                self.emulator = self._is_emulator(i)
                if self.emulator:  # its lateness count from this run's start (reserved EEPROM: torque off)
                    self._write(i, P.EMULATOR_LATE_COUNT, 0)
                    self._write(i, P.EMULATOR_WORST_LATE, 0)
            self._write(i, P.BUS_WATCHDOG, 0)  # clear an expiry (goal values are read-only until then)
            self._write(i, P.OPERATING_MODE, P.MODE_PWM)
            self._write(i, P.PWM_LIMIT, self.pwm_limit)
            self._write(i, P.GOAL_PWM, 0)
            self._write(i, P.TORQUE_ENABLE, 1)
        # armed last, all together, so that no servo waits on the others' set-up (the runner's first
        # cycle follows at once); a RAM field, writable with the torque on
        for i in self.ids:
            self._write(i, P.BUS_WATCHDOG, self.watchdog_units)
        self.commanded[:] = 0
        self.reader = sdk.GroupSyncRead(self.port, self.ph, *SPAN)
        for i in self.ids:
            self.reader.addParam(i)

    def _is_emulator(self, dxl_id: int) -> bool:
        """Whether servo ``dxl_id``'s Model Information is the emulator's marker (a servo that does not
        answer this read is taken for a servo: a real arm runs as it always has)."""
        value, result, error = self.ph.read4ByteTxRx(self.port, dxl_id, P.MODEL_INFORMATION[0])
        return result == self.sdk.COMM_SUCCESS and not error & 0x7F and value == P.EMULATOR_MARKER

    def emulator_report(self) -> dict[str, Any] | None:
        """On adaptarm's emulator: how often it ran late itself since this run's open and by how much at
        worst (``late``, ``worst_ms``), with this machine's one-minute load average (``load``); None on
        servos.  ``late`` is None when the emulator did not answer the read (a bus fault)."""
        if not self.emulator:
            return None
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        # from the marker on, so that a late reply to an earlier request (after a timeout) is not taken for this one
        addr = P.MODEL_INFORMATION[0]
        size = P.EMULATOR_WORST_LATE[0] + P.EMULATOR_WORST_LATE[1] - addr
        self.port.is_using = False  # after a transfer cut short (the runner asks on its way out of an error)
        try:
            serial = getattr(self.port, "ser", None)
            if serial is not None:
                serial.reset_input_buffer()
            data, result, error = self.ph.readTxRx(self.port, self.ids[0], addr, size)
        except OSError:
            result, data = None, []
        raw = bytes(data)
        if result != self.sdk.COMM_SUCCESS or len(raw) != size or int.from_bytes(raw[:4], "little") != P.EMULATOR_MARKER:
            return {"late": None, "worst_ms": None, "load": load}

        def field(f: tuple[int, int]) -> int:
            return int.from_bytes(raw[f[0] - addr:f[0] - addr + f[1]], "little")

        late, worst = field(P.EMULATOR_LATE_COUNT), field(P.EMULATOR_WORST_LATE) * P.EMULATOR_LATE_UNIT
        return {"late": late, "worst_ms": 1e3 * worst, "load": load}

    def _write(self, dxl_id: int, field: tuple[int, int], value: int) -> None:
        addr, size = field
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[size]
        result, error = fn(self.port, dxl_id, addr, int(value) & ((1 << (8 * size)) - 1))
        self._check(result, error, dxl_id, f"write {addr}")

    def read(self) -> Reading:
        try:
            return self._read()
        except OSError as exc:  # pyserial's SerialException: a pulled cable, a vanished device
            raise BackendError(f"serial port {self.port_name}: {exc}") from None

    def _read(self) -> Reading:
        # the sync read through the packet handler, so each servo's status error byte is kept
        param = bytes(self.ids)
        result = self.ph.syncReadTx(self.port, SPAN[0], SPAN[1], list(param), len(param), False)
        if result != self.sdk.COMM_SUCCESS:
            raise BackendError(f"sync read: {self.ph.getTxRxResult(result)}")
        raw: dict[int, bytes] = {}
        alerts = []
        for i in self.ids:
            data, result, error = self.ph.readRx(self.port, i, SPAN[1])
            if result != self.sdk.COMM_SUCCESS:
                raise BackendError(f"servo {i}, sync read: {self.ph.getTxRxResult(result)}")
            if error & P.ERR_ALERT:
                alerts.append(i)
            raw[i] = bytes(data)
        n = self.n_joints
        q, dq, cur, pwm, temp, bits = (np.zeros(n) for _ in range(6))

        def field(i: int, f: tuple[int, int]) -> int:
            start = f[0] - SPAN[0]
            return P.signed(int.from_bytes(raw[i][start:start + f[1]], "little"), f[1])

        for j, ids in enumerate(self.joints):
            lead = ids[0]
            d = self.dirs[j]
            q[j] = d * (field(lead, P.PRESENT_POSITION) * P.POSITION_UNIT - self.offsets[j]) / self.gear[j]
            dq[j] = d * field(lead, P.PRESENT_VELOCITY) * P.VELOCITY_UNIT / self.gear[j]
            cur[j] = d * sum(field(i, P.PRESENT_CURRENT) for i in ids) * P.CURRENT_UNIT
            pwm[j] = d * field(lead, P.PRESENT_PWM) / P.PWM_FULL
            temp[j] = max(field(i, P.PRESENT_TEMPERATURE) for i in ids)
        for i in alerts:
            value, result, error = self.ph.read1ByteTxRx(self.port, i, P.HARDWARE_ERROR_STATUS[0])
            j = next(k for k, ids in enumerate(self.joints) if i in ids)
            bits[j] = float(value) if result == self.sdk.COMM_SUCCESS else 255.0
        if self.watchdog_units:
            self._check_watchdog(raw)
        return Reading(q=q, dq=dq, current=cur, pwm=pwm, temperature=temp, error_bits=bits)

    def _check_watchdog(self, raw: dict[int, bytes]) -> None:
        """A servo that applies no PWM although it was sent some: read its Bus Watchdog; an expiry means
        it stopped driving on its own (the controller was silent for longer than the watchdog time)."""
        start = P.PRESENT_PWM[0] - SPAN[0]
        for j, ids in enumerate(self.joints):
            if self.commanded[j] == 0:
                continue
            for i in ids:
                if int.from_bytes(raw[i][start:start + 2], "little") != 0:
                    continue
                value, result, error = self.ph.read1ByteTxRx(self.port, i, P.BUS_WATCHDOG[0])
                self._check(result, error, i, "read Bus Watchdog")
                if value == P.WATCHDOG_EXPIRED:
                    raise WatchdogExpired(self._expired(i))

    def write(self, duty: FloatArray) -> None:
        try:
            self._write_duty(duty)
        except OSError as exc:
            raise BackendError(f"serial port {self.port_name}: {exc}") from None

    def _write_duty(self, duty: FloatArray) -> None:
        self.writer.clearParam()
        for j, ids in enumerate(self.joints):
            raw = int(round(np.clip(self.dirs[j] * float(duty[j]), -1.0, 1.0) * P.PWM_FULL))
            raw = max(-self.pwm_limit, min(self.pwm_limit, raw))
            self.commanded[j] = raw
            for i in ids:
                self.writer.addParam(i, list(P.to_bytes(raw, 2)))
        result = self.writer.txPacket()
        if result != self.sdk.COMM_SUCCESS:
            raise BackendError(f"sync write: {self.ph.getTxRxResult(result)}")

    def skipped(self, cycles: int) -> None:
        """After a stall (the runner skipped cycles): if it outlasted the watchdog, the servos have
        stopped by themselves; say so rather than drive on blind."""
        if self.watchdog_units and self.is_open:
            for i in self.ids:
                value, result, error = self.ph.read1ByteTxRx(self.port, i, P.BUS_WATCHDOG[0])
                self._check(result, error, i, "read Bus Watchdog")
                if value == P.WATCHDOG_EXPIRED:
                    raise WatchdogExpired(self._expired(i))

    def _expired(self, dxl_id: int) -> str:
        return (f"servo {dxl_id}: its Bus Watchdog expired (no instruction for more than {20 * self.watchdog_units} "
                "ms): it stopped driving")

    def stop(self) -> None:
        """Goal PWM 0 on every servo (one sync write), then on each servo torque off and, once that
        went through, Bus Watchdog 0 (clears an expiry), and Goal PWM 0; errors are collected, never
        raised half-way, so every servo is tried."""
        if not self.is_open:
            return
        failures = []
        # a transfer cut short (a signal, a serial error) leaves the SDK's port marked busy: free it
        self.port.is_using = False
        try:
            self.port.clearPort()
        except OSError as exc:
            failures.append(f"clear port: {exc}")
        try:
            self.write(np.zeros(self.n_joints))
        except BackendError as exc:
            failures.append(str(exc))
        for i in self.ids:
            try:
                self._write(i, P.TORQUE_ENABLE, 0)
                torque_off = True
            except (BackendError, OSError) as exc:
                failures.append(str(exc))
                torque_off = False
            # the watchdog is cleared only once the torque is off: a servo whose torque-off was lost
            # keeps it armed (or expired), its last line of defence
            for field in ((P.BUS_WATCHDOG, P.GOAL_PWM) if torque_off else (P.GOAL_PWM,)):
                try:
                    self._write(i, field, 0)
                except (BackendError, OSError) as exc:
                    failures.append(str(exc))
        self.stop_failures = failures

    def close(self) -> None:
        if self.port is not None and self.is_open:
            self.port.closePort()
        self.is_open = False

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "port": self.port_name, "ids": self.joints, "baudrate": self.cfg.baudrate,
                "bus_watchdog_ms": 20 * self.watchdog_units if self.watchdog_units else "off",
                "emulated": EMULATOR if self.emulator else emulated_port(self.port_name)}


EMULATOR = "adaptarm's bus emulator (hw emulate)"  # describe()'s "emulated" once the marker was read


def emulated_port(port: str) -> str | None:
    """What the port is when it is not a serial adapter: ``"a pseudo-terminal"`` for a pty (Linux
    ``/dev/pts/N``, macOS ``/dev/ttysNNN``: what ``adaptarm hw emulate`` opens), else None.  The runner
    says so when cycles were late, so that an emulator that could not keep up on a busy machine is not
    taken for an arm whose bus is late."""
    import os

    real = os.path.realpath(port)
    return "a pseudo-terminal" if real.startswith(("/dev/pts/", "/dev/ttys")) else None
