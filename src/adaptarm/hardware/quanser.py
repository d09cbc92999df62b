"""The ``qarm`` backend: the Quanser QArm through the Quanser SDK for Python (``quanser.hardware.HIL``).

As the thesis ran it: shoulder and elbow (QArm joints 1 and 2) in PWM mode, base and wrist (joints
0 and 3) in position mode holding their angles.  Call sequence (``qarm.md``):

1. ``HIL()``, ``open("qarm_usb", "0")`` (or the virtual QArm's ``"0@tcpip://localhost:18900?nagle='off'"``),
   ``set_card_specific_options("j0_mode=0;j1_mode=1;j2_mode=1;j3_mode=0;gripper_mode=0;...",
   MAX_STRING_LENGTH)``;
2. each cycle ``read`` of analog channels 5-9 (currents [A]) and other channels 1000-1004 (angles
   [rad]), 3000-3004 (speeds [rad/s]), 10000-10004 (temperatures [C]) and 11000-11004 (measured PWM),
   then ``write`` of other channels 1000 and 1003 (base and wrist position commands) and 11001,
   11002 (shoulder and elbow PWM, signed duty -1..1);
3. stop: ``write`` of zero PWM on 11000-11003 (every path: completion, trip, exception, signal),
   then ``close``.

The board's watchdog guards against a host that dies or freezes (``[qarm] watchdog_ms``): at open,
after the board options, ``watchdog_set_other_expiration_state`` sets the expiration state of the PWM
channels 11000-11003 to zero duty and ``watchdog_start(timeout)`` arms it; each cycle
``watchdog_reload`` comes before the ``write`` (False: it expired, the board has zeroed the PWM: an
error); the stop clears an expiry (``watchdog_is_expired``, ``watchdog_clear``), writes the zero PWM
and then ``watchdog_stop``.  Without an armed watchdog a HIL board keeps driving the outputs last
written: a board that refuses the watchdog is refused unless ``watchdog_ms = "off"``.

The SDK comes from Quanser's installer, not from a package index: it is imported only when this
backend is used, and its absence is a clear error.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray
from ..errors import ParameterError
from .backends import Backend, BackendError, Reading

READ_ANALOG = np.array([5, 6, 7, 8, 9], dtype=np.int32)  # currents
READ_OTHER = np.array([1000, 1001, 1002, 1003, 1004, 3000, 3001, 3002, 3003, 3004, 10000, 10001, 10002, 10003, 10004,
                       11000, 11001, 11002, 11003, 11004], dtype=np.int32)
WRITE_OTHER = np.array([1000, 1003, 11001, 11002], dtype=np.int32)  # base, wrist position; shoulder, elbow PWM
ZERO_PWM = np.array([11000, 11001, 11002, 11003], dtype=np.int32)
JOINTS = (1, 2)  # shoulder, elbow: the thesis's two joints
BOARD_OPTIONS = "j0_mode=0;j1_mode=1;j2_mode=1;j3_mode=0;gripper_mode=0;"


def _sdk() -> Any:
    try:
        from quanser import hardware
    except ImportError:
        raise ParameterError("--backend", "the qarm backend needs the Quanser SDK for Python (quanser.hardware), "
                                          "installed with Quanser's installer (QUARC or the Quanser SDK), not from "
                                          "a package index") from None
    return hardware


class QArmBackend(Backend):
    name = "qarm"
    n_joints = 2

    def __init__(self, identifier: str = "0", board: str = "qarm_usb", *, watchdog_ms: float | str = "auto",
                 period: float = 0.002) -> None:
        self.watchdog_s = board_watchdog_seconds(watchdog_ms, period)
        self.hw = _sdk()
        self.identifier, self.board = identifier, board
        self.watchdog_armed = False
        self.hold = np.zeros(2)  # base and wrist angles held in position mode [rad]: read at open
        self.card: Any = None
        self.stop_failures: list[str] = []
        self.analog = np.zeros(len(READ_ANALOG))
        self.other = np.zeros(len(READ_OTHER))
        self.out = np.zeros(len(WRITE_OTHER))

    def _call(self, what: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except self.hw.HILError as exc:
            message = exc.get_error_message() if hasattr(exc, "get_error_message") else str(exc)
            raise BackendError(f"QArm {what}: {message}") from None

    def open(self) -> None:
        self.card = self.hw.HIL()
        self._call("open", self.card.open, self.board, self.identifier)
        if not self.card.is_valid():
            raise BackendError(f"QArm open: no valid card {self.board!r} at {self.identifier!r}")
        self._call("board options", self.card.set_card_specific_options, BOARD_OPTIONS, self.hw.MAX_STRING_LENGTH)
        if self.watchdog_s is not None:
            self._arm_watchdog()
        self.read()  # the base and wrist hold the angles they are at now
        self.hold = self.other[[0, 3]].copy()

    def _arm_watchdog(self) -> None:
        try:
            self.card.watchdog_set_other_expiration_state(ZERO_PWM, len(ZERO_PWM), np.zeros(len(ZERO_PWM)))
            self.card.watchdog_start(self.watchdog_s)
        except (self.hw.HILError, AttributeError) as exc:
            message = exc.get_error_message() if hasattr(exc, "get_error_message") else str(exc)
            raise BackendError(f"QArm watchdog: the board did not arm it ({message}); without it a host that dies "
                               "leaves the last PWM applied. Set [qarm] watchdog_ms = \"off\" to run without one"
                               ) from None
        self.watchdog_armed = True

    def read(self) -> Reading:
        self._call("read", self.card.read, READ_ANALOG, len(READ_ANALOG), None, 0, None, 0, READ_OTHER, len(READ_OTHER),
                   self.analog, None, None, self.other)
        j = list(JOINTS)
        o = self.other
        return Reading(q=o[0:5][j].copy(), dq=o[5:10][j].copy(), current=self.analog[j].copy(),
                       pwm=o[15:20][j].copy(), temperature=o[10:15][j].copy(), error_bits=np.zeros(2))

    def write(self, duty: FloatArray) -> None:
        if self.watchdog_armed and not self._call("watchdog reload", self.card.watchdog_reload):
            raise BackendError(f"QArm watchdog expired (no write for more than {1e3 * self.watchdog_s:g} ms): "
                               "the board set the PWM to zero")
        self.out[0], self.out[1] = self.hold
        self.out[2:4] = np.clip(np.asarray(duty, dtype=float), -1.0, 1.0)
        self._call("write", self.card.write, None, 0, None, 0, None, 0, WRITE_OTHER, len(WRITE_OTHER), None, None, None,
                   self.out)

    def stop(self) -> None:
        """Zero PWM on every joint's PWM channel (in PWM mode zero duty is no torque); errors are kept,
        not raised, so that close still runs."""
        if self.card is None:
            return
        failures = []
        if self.watchdog_armed:
            try:  # an expired watchdog holds the outputs at its (zero) state: clear it so the write goes out
                if self.card.watchdog_is_expired():
                    self.card.watchdog_clear()
            except Exception as exc:  # noqa: BLE001 - stopping must not stop half-way
                failures.append(f"watchdog clear: {exc}")
        try:
            self.card.write(None, 0, None, 0, None, 0, ZERO_PWM, len(ZERO_PWM), None, None, None, np.zeros(len(ZERO_PWM)))
        except Exception as exc:  # noqa: BLE001
            failures.append(f"zero PWM: {exc}")
        if self.watchdog_armed and not failures:
            try:  # only after the zero PWM went out: until then the watchdog guards (it expires on its own)
                self.card.watchdog_stop()
                self.watchdog_armed = False
            except Exception as exc:  # noqa: BLE001
                failures.append(f"watchdog stop: {exc}")
        self.stop_failures = failures

    def close(self) -> None:
        if self.card is not None:
            try:
                self.card.close()
            finally:
                self.card = None

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "board": self.board, "identifier": self.identifier, "options": BOARD_OPTIONS,
                "watchdog_ms": "off" if self.watchdog_s is None else 1e3 * self.watchdog_s}


def board_watchdog_seconds(setting: float | str, period: float) -> float | None:
    """The board watchdog's timeout [s] for ``setting`` (``qarm.watchdog_ms``) at the control ``period``;
    None: off.  It must span at least two periods (refused, naming the setting)."""
    if setting == "off":
        return None
    seconds = max(5.0 * period, 0.010) if setting == "auto" else float(setting) / 1e3
    if seconds < 2.0 * period:
        raise ParameterError("qarm.watchdog_ms", f"the board watchdog ({1e3 * seconds:g} ms) must span at least two "
                                                 f"control periods ({2e3 * period:g} ms)")
    return seconds
