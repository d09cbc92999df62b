"""The Dynamixel bus emulator on a simulated clock, for the tests that drive the real SDK through it.

:func:`simulated_bus` starts a :class:`~adaptarm.hardware.emulator.BusEmulator` in lockstep with a
:class:`~tests.support_clock.FakeClock`: its plant and its Bus Watchdogs follow the fake clock, and
every move of the clock first waits until the emulator has handled the bytes the SDK sent, so each
packet is handled at the simulated time it was sent.  What is left of the wall clock is the SDK's own
reply timeout, which :func:`patient_sdk` makes long enough for a busy machine.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from .support_clock import FakeClock

# [ms] the SDK waits 2 x LATENCY_TIMER + 2 ms for a reply: 0.5 s, so that an emulator on a busy
# machine (the same process, sharing its cores) is never taken for a servo that did not answer
PATIENT_LATENCY_MS = 250


def patient_sdk(monkeypatch: pytest.MonkeyPatch, latency_ms: float = PATIENT_LATENCY_MS) -> float:
    """The SDK's latency allowance (``port_handler.LATENCY_TIMER``, 16 ms: a USB adapter's default)
    made ``latency_ms``; returns the reply timeout that follows [s], which a ``slow`` fault must exceed."""
    port_handler = pytest.importorskip("dynamixel_sdk.port_handler")
    monkeypatch.setattr(port_handler, "LATENCY_TIMER", latency_ms)
    return (2.0 * latency_ms + 2.0) / 1000.0


@contextmanager
def simulated_bus(config: Any, monkeypatch: pytest.MonkeyPatch, clock: FakeClock | None = None,
                  identify: bool = True) -> Iterator[tuple[FakeClock, Any]]:
    """``(clock, emulator)``: the emulator of ``config`` in lockstep with ``clock`` (a new one by
    default), the SDK patient, and the clock's every move waiting for the emulator to handle what
    the SDK sent it first.  ``identify=False``: its servos do not carry the emulator's marker, so the
    backend takes them for an arm's."""
    sdk = pytest.importorskip("dynamixel_sdk")
    from adaptarm.hardware.emulator import BusEmulator

    patient_sdk(monkeypatch)
    clock = clock or FakeClock()
    sent = [0]
    write = sdk.PortHandler.writePort

    def counted(port: Any, packet: Any) -> Any:
        written = write(port, packet)
        sent[0] += len(packet)  # what the SDK sent, which the emulator must have handled before time moves
        return written

    monkeypatch.setattr(sdk.PortHandler, "writePort", counted)
    with BusEmulator(config, clock=clock.peek, lockstep=True, identify=identify) as emulator:
        clock.before_move.append(lambda: emulator.settle(sent[0]))
        try:
            yield clock, emulator
        finally:
            clock.before_move.clear()
