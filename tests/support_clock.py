"""A simulated clock for the tests of real-time code: the runner's pacing, the supervisor's deadlines,
the bus emulator's plant and watchdog, and signals sent at a given time, without the wall clock.

:class:`FakeClock` moves only when the test's code asks it to (a reading, a sleep, :meth:`FakeClock.advance`),
so what a paced run does depends on what the test stalls, never on how busy the machine is.  The few
tests that follow the real clock on purpose are marked ``wallclock`` and scale their bounds with
:func:`load_factor`.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from typing import Any

START = 1000.0  # [s] where a fake clock starts: far from 0, so that a time taken for an offset shows


class FakeClock:
    """A monotonic clock [s] that a test drives.

    Each reading (calling the clock) moves it by ``tick``, so that a loop that spins on it until a
    deadline ends; :meth:`sleep` moves it by the time asked; :meth:`advance` by any amount (a read that
    takes that long).  Actions scheduled with :meth:`at` run, once and in order of their times, in the
    thread that moves the clock past them.  :meth:`peek` reads it without moving it: for other threads
    (the bus emulator's), whose readings must not move the test's time.  The callables in
    ``before_move`` run before each sleep and advance (not before a reading's tick): what must have
    happened at the present time first (the emulator handling what was sent to it).

    Parameters
    ----------
    tick : seconds each reading moves the clock (> 0: the runner spins on it for the last fraction of a
        millisecond before a deadline).
    start : the clock's reading before the first move [s].
    """

    def __init__(self, tick: float = 1e-6, start: float = START) -> None:
        if not tick > 0:
            raise ValueError(f"tick must be > 0, got {tick!r}")
        self.tick = float(tick)
        self.start = float(start)
        self.now = float(start)
        self._due: list[tuple[float, int, Callable[[], Any]]] = []
        self.fired: list[float] = []  # the elapsed times [s] at which scheduled actions ran
        self.before_move: list[Callable[[], Any]] = []

    def __call__(self) -> float:
        self._move(self.tick)
        return self.now

    def peek(self) -> float:
        """The time now, without moving the clock."""
        return self.now

    @property
    def elapsed(self) -> float:
        """Seconds since the clock started."""
        return self.now - self.start

    def sleep(self, seconds: float) -> None:
        """What ``time.sleep`` is to the wall clock: the clock moves by ``seconds`` (none if negative)."""
        self.advance(max(0.0, float(seconds)))

    def advance(self, seconds: float) -> None:
        """Move the clock by ``seconds`` (>= 0), running the actions whose times it passes."""
        if seconds < 0:
            raise ValueError(f"a monotonic clock does not go back ({seconds!r} s)")
        for settle in self.before_move:
            settle()
        self._move(seconds)

    def _move(self, seconds: float) -> None:
        self.now += seconds
        while self._due and self._due[0][0] <= self.now:
            when, _, action = self._due.pop(0)
            self.fired.append(when - self.start)
            action()

    def at(self, elapsed: float, action: Callable[[], Any]) -> None:
        """Run ``action()`` when the clock passes ``elapsed`` seconds after its start.  A paced run that
        starts on a fresh clock has its cycle ``k`` at ``k h`` of elapsed time (within the clock's ticks),
        so ``at(0.5, ...)`` acts during the sleep before the run's first cycle at or after 0.5 s."""
        self._due.append((self.start + float(elapsed), len(self._due), action))
        self._due.sort(key=lambda item: item[:2])

    def signal_at(self, elapsed: float, sig: signal.Signals) -> None:
        """Send this process ``sig`` when the clock passes ``elapsed`` seconds (in the thread that moves
        the clock: the main one, whose handler then runs before its next line)."""
        self.at(elapsed, lambda: os.kill(os.getpid(), sig))


def load_factor() -> float:
    """How many times over this machine's cores are asked for: the one-minute load average per core,
    at least 1.  A ``wallclock`` test multiplies its time bounds by it, so that it holds on a busy machine."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # not on every platform
        return 1.0
    return max(1.0, load / (os.cpu_count() or 1))
