"""Hardware run configurations (TOML, validated; unknown keys are rejected with the valid ones).

Example (``examples/qarm-pac-60.toml``)::

    scenario = "qarm-deficiency60"   # what runs: model, controller gains, trajectory, actuator chain
    controller = "pac"
    duration = 20.0                  # [s]
    soft_start = 2.0                 # [s] ramp from the measured pose onto the trajectory (0: off; at most 3600)
    [settings]                       # scenario settings, as with --set
    rate_hz = 500.0
    [supervisor]
    joint_lower_deg = [-85.0, -95.0]
    joint_upper_deg = [85.0, 75.0]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..errors import ParameterError
from ..scenarios.base import parse_model, read_toml


class SupervisorConfig(BaseModel):
    """The safety rules (each can be switched off by setting it to None, where it says so)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    joint_lower_deg: list[float] = [-85.0, -95.0]  # QArm shoulder, elbow
    joint_upper_deg: list[float] = [85.0, 75.0]
    position_margin_deg: float = Field(2.0, ge=0)  # trips this far inside the limits
    speed_limit: float | None = Field(3.0, gt=0)  # [rad/s] per joint; None: off
    pwm_cap: float = Field(0.4, gt=0, le=1)  # |duty| above it trips (the chain's saturation keeps below)
    frozen_cycles: int | None = Field(100, ge=2)  # identical readings in a row while driving; None: off
    max_missed_in_row: int | None = Field(10, ge=1)  # consecutive missed deadlines; None: off
    # against adaptarm's bus emulator (its marker read at open), where the arm is software and the lateness
    # is this machine's: "warn" counts max_missed_in_row being reached (run.json, a warning) instead of
    # tripping; "trip" trips as on an arm.  A real arm always trips
    missed_on_emulator: Literal["warn", "trip"] = "warn"
    # a run that completes with more of its deadlines missed (late or skipped) than this fraction is
    # "completed_late" (exit 4): it did not run at its rate, and its log has the gaps; None: off
    max_missed_fraction: float | None = Field(0.01, ge=0, le=1)
    temperature_limit: float | None = Field(50.0, gt=0)  # [C] (qarm.md: keep the motors below 50 C); None: off
    check_gain_condition: bool = True  # pre-flight: refuse gains that violate (3.37)

    @model_validator(mode="after")
    def _limits(self) -> SupervisorConfig:
        if len(self.joint_lower_deg) != len(self.joint_upper_deg):
            raise ValueError("joint_lower_deg and joint_upper_deg need the same length")
        import math

        values = [*self.joint_lower_deg, *self.joint_upper_deg, self.position_margin_deg, self.pwm_cap,
                  *(v for v in (self.speed_limit, self.temperature_limit) if v is not None)]
        if not all(math.isfinite(v) for v in values):
            raise ValueError("limits, margin, caps and thresholds must be finite numbers")
        if any(lo >= hi for lo, hi in zip(self.joint_lower_deg, self.joint_upper_deg, strict=True)):
            raise ValueError("each joint_lower_deg must be below its joint_upper_deg")
        return self


class SimConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    paced: bool = True  # follow the wall clock; False: as fast as possible


class DynamixelConfig(BaseModel):
    """The servos of the ``dynamixel`` backend (Protocol 2.0, PWM control mode)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    port: str = "/dev/ttyUSB0"
    baudrate: int = 1_000_000
    ids: list[list[int]] = [[1], [2]]  # servo IDs per joint (a joint may have several, e.g. the QArm shoulder)
    directions: list[float] = [1.0, 1.0]  # +1 or -1 per joint
    offsets: list[float] = [0.0, 0.0]  # [rad] servo angle at joint angle zero, per joint
    gear: list[float] = [1.0, 1.0]  # servo turns per joint turn (a belt or gear after the servo's horn)
    # the servos' Bus Watchdog (address 98): a servo that hears no instruction for this long stops
    # driving by itself (a dead or frozen controller).  "auto": 5 control periods, rounded up to whole
    # 20 ms units (20 ms at 500 Hz); a number of ms (a multiple of 20, 20..2540); "off": not armed
    bus_watchdog_ms: int | float | Literal["auto", "off"] = "auto"

    @model_validator(mode="after")
    def _shape(self) -> DynamixelConfig:
        n = len(self.ids)
        if len(self.directions) != n or len(self.offsets) != n or len(self.gear) != n:
            raise ValueError(f"ids, directions, offsets and gear need one entry per joint ({n})")
        import math

        if any(not (g > 0 and math.isfinite(g)) for g in self.gear) or not all(math.isfinite(o) for o in self.offsets):
            raise ParameterError("dynamixel.gear", "gear ratios must be finite and > 0, offsets finite")
        if self.baudrate not in (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000, 4500000):
            raise ParameterError("dynamixel.baudrate", f"must be one the X series supports (57600 ... 4500000), got {self.baudrate}")
        flat = [i for ids in self.ids for i in ids]
        if not all(ids for ids in self.ids) or len(set(flat)) != len(flat) or not all(0 <= i <= 252 for i in flat):
            raise ParameterError("dynamixel.ids", "each joint needs servo IDs in 0..252, none used twice")
        if any(d not in (1.0, -1.0) for d in self.directions):
            raise ParameterError("dynamixel.directions", "must be +1 or -1")
        wd = self.bus_watchdog_ms
        if not isinstance(wd, str):
            if not (20 <= wd <= 2540 and wd % 20 == 0):
                raise ParameterError("dynamixel.bus_watchdog_ms", "must be \"auto\", \"off\" or a multiple of 20 ms "
                                                                  f"in 20..2540 (the register counts 20 ms units), got {wd}")
            self.bus_watchdog_ms = int(wd)
        return self


class QArmConfig(BaseModel):
    """The ``qarm`` backend: ``identifier`` "0" is the USB arm; the virtual QArm is
    "0@tcpip://localhost:18900?nagle='off'" (``--port`` overrides it)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    board: str = "qarm_usb"
    identifier: str = "0"
    # the board's watchdog (HIL watchdog_start): when the host stops writing for this long, the board
    # sets the PWM channels to zero.  "auto": 5 control periods (at least 10 ms); a number of ms; "off":
    # not armed.  A board that has no watchdog is refused unless this is "off".
    watchdog_ms: float | Literal["auto", "off"] = "auto"

    @model_validator(mode="after")
    def _watchdog(self) -> QArmConfig:
        wd = self.watchdog_ms
        if not isinstance(wd, str) and not (1.0 <= wd <= 10_000.0):
            raise ParameterError("qarm.watchdog_ms", f"must be \"auto\", \"off\" or a number of ms in 1..10000, got {wd}")
        return self


MAX_SOFT_START = 3600.0  # [s] the longest soft start accepted


class HwConfig(BaseModel):
    """A hardware run."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    scenario: str = "qarm-deficiency60"
    controller: str = "pac"
    settings: dict[str, Any] = {}
    duration: float = Field(20.0, gt=0, le=24 * 3600)
    # [s] the ramp onto the trajectory: 0 (off) to an hour (a longer one is no soft start, and its
    # powers overflow mid-run)
    soft_start: float = Field(2.0, ge=0, le=MAX_SOFT_START)
    engine: Literal["auto", "python"] = "auto"  # auto: the compiled controller + chain step when available
    log_chunk: int = Field(250, ge=1, le=1_000_000)  # samples per flushed log chunk
    supervisor: SupervisorConfig = SupervisorConfig()
    sim: SimConfig = SimConfig()
    dynamixel: DynamixelConfig = DynamixelConfig()
    qarm: QArmConfig = QArmConfig()


def load_config(path: str | Path) -> HwConfig:
    """Read and validate a configuration; errors name the key."""
    return parse_config(read_toml(path, "CONFIG"))


def parse_config(data: dict[str, Any]) -> HwConfig:
    sections = {"supervisor": SupervisorConfig, "sim": SimConfig, "dynamixel": DynamixelConfig, "qarm": QArmConfig}
    return parse_model(HwConfig, data, "CONFIG", sections)
