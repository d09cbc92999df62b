"""Dynamixel Protocol 2.0 on the servo's side (for the bus emulator), and the XM540's control table.

Written from the ROBOTIS e-manual (Protocol 2.0 packet format, CRC-16 with polynomial 0x8005, byte
stuffing of ``FF FF FD`` in the body) independently of ``dynamixel-sdk``, which the backend uses on
the other side of the wire; the tests check one against the other.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..simulation.plant import DYNAMIXEL_SPEED_UNIT

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST_ID = 0xFE
INST_PING, INST_READ, INST_WRITE, INST_STATUS = 0x01, 0x02, 0x03, 0x55
INST_SYNC_READ, INST_SYNC_WRITE = 0x82, 0x83
ERR_ALERT = 0x80  # status error byte: a hardware error is set (read Hardware Error Status)
ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE, ERR_ACCESS = 0x02, 0x03, 0x04, 0x07

# XM540-W270 control table (e-manual): address, size
MODEL_NUMBER, XM540_W270 = (0, 2), 1120
MODEL_INFORMATION = (2, 4)  # vendor-defined; adaptarm's emulator puts EMULATOR_MARKER here
FIRMWARE_VERSION = (6, 1)
ID = (7, 1)
OPERATING_MODE = (11, 1)  # 16: PWM control mode
PWM_LIMIT = (36, 2)  # 0..885
TORQUE_ENABLE = (64, 1)
HARDWARE_ERROR_STATUS = (70, 1)  # bit 0 input voltage, 2 overheating, 3 encoder, 4 electrical shock, 5 overload
BUS_WATCHDOG = (98, 1)  # 0 off (and clears an expiry), 1..127 armed in units of 20 ms, -1 (0xFF) expired
GOAL_PWM = (100, 2)  # signed, 885 = 100 % duty
PRESENT_PWM = (124, 2)
PRESENT_CURRENT = (126, 2)  # signed, 2.69 mA per unit
PRESENT_VELOCITY = (128, 4)  # signed, 0.229 rev/min per unit
PRESENT_POSITION = (132, 4)  # signed, 4096 per revolution
PRESENT_TEMPERATURE = (146, 1)  # C
MODE_PWM = 16
PWM_FULL = 885
CURRENT_UNIT = 2.69e-3  # A
VELOCITY_UNIT = DYNAMIXEL_SPEED_UNIT  # rad/s per unit (0.229 rpm), shared with the simulated sensor
POSITION_UNIT = 2.0 * 3.141592653589793 / 4096.0  # rad
HW_OVERHEATING, HW_OVERLOAD = 0x04, 0x20
WATCHDOG_UNIT = 0.020  # s per Bus Watchdog unit
WATCHDOG_MAX = 127
WATCHDOG_EXPIRED = 0xFF  # the register's -1: the servo stopped, its goal values are read-only until 0 is written

# adaptarm's bus emulator identifies itself, so that a runner can tell its lateness (this machine's) from an
# arm's: Model Information reads "AEMU", and the reserved EEPROM bytes 14-19 (no XM540 field; read only
# once the marker was seen) hold the emulator's own count of the times it ran late since the count was last
# cleared (a write of zeros, torque off), and the worst of those [0.1 ms, saturating]
EMULATOR_MARKER = int.from_bytes(b"AEMU", "little")
EMULATOR_LATE_COUNT = (14, 4)
EMULATOR_WORST_LATE = (18, 2)
EMULATOR_LATE_UNIT = 1e-4  # s per unit of EMULATOR_WORST_LATE


def crc16(data: bytes) -> int:
    """CRC-16 of Protocol 2.0: polynomial 0x8005, initial value 0, no reflection (bitwise)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` in the instruction/parameter field."""
    out = bytearray()
    for b in body:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


def packet(dxl_id: int, instruction: int, params: bytes = b"", error: int | None = None) -> bytes:
    """A whole packet (a status packet when ``error`` is given)."""
    body = bytes([instruction]) + (bytes([error]) if error is not None else b"") + params
    body = stuff(body)
    length = len(body) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


@dataclass(frozen=True)
class Instruction:
    dxl_id: int
    instruction: int
    params: bytes


class PacketReader:
    """Accumulates bytes and yields complete instruction packets; a damaged one yields ``(id, why)``:
    ``"crc"`` (the servo answers it with a CRC error) or ``"malformed"`` (too short to hold an
    instruction: ignored, as a servo does)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[Instruction | tuple[int, str]]:
        self.buf.extend(data)
        out: list[Instruction | tuple[int, str]] = []
        while True:
            start = self.buf.find(HEADER)
            if start < 0:
                del self.buf[: max(0, len(self.buf) - 3)]
                return out
            del self.buf[:start]
            if len(self.buf) < 7:
                return out
            length = self.buf[5] | (self.buf[6] << 8)
            total = 7 + length
            if length < 3:  # no room for an instruction byte and the CRC: not a packet (a servo ignores it)
                out.append((self.buf[4], "malformed"))
                del self.buf[:min(total, len(self.buf))]
                continue
            if len(self.buf) < total:
                return out
            raw = bytes(self.buf[:total])
            del self.buf[:total]
            crc = raw[-2] | (raw[-1] << 8)
            if crc16(raw[:-2]) != crc:
                out.append((raw[4], "crc"))
                continue
            body = unstuff(raw[7:-2])
            out.append(Instruction(raw[4], body[0], body[1:]))


def signed(value: int, size: int) -> int:
    bits = 8 * size
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def to_bytes(value: int, size: int) -> bytes:
    return int(value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")
