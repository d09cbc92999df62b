"""The time grid of a log: one period, with gaps of whole periods where cycles were skipped.

A paced run (``adaptarm hw run``) that wakes after more than one deadline skips the cycles whose
deadlines passed (:mod:`adaptarm.hardware.runner`): its log's time then jumps by a whole number of
periods, and the arm held the last duty meanwhile.  :func:`sample_grid` finds the period, the cycle of
each sample and the gaps; a log whose steps are not whole periods is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from ..errors import ParameterError


@dataclass(frozen=True)
class SampleGrid:
    """Where a log's samples lie on its period grid.

    Attributes
    ----------
    period : the grid's step [s]
    cycles : (N,) each sample's cycle, counted from the first sample's (0)
    """

    period: float
    cycles: np.ndarray

    @property
    def skipped(self) -> int:
        """Cycles of the grid without a sample (in the gaps)."""
        return int(self.cycles[-1]) + 1 - int(self.cycles.shape[0])

    @property
    def gaps(self) -> int:
        """Places where the time jumps by more than one period."""
        return int(np.count_nonzero(np.diff(self.cycles) > 1))

    def segments(self) -> list[tuple[int, int]]:
        """``(start, stop)`` sample ranges without a gap (``stop`` exclusive), in order."""
        cuts = (np.flatnonzero(np.diff(self.cycles) > 1) + 1).tolist()
        bounds = [0, *cuts, int(self.cycles.shape[0])]
        return list(zip(bounds[:-1], bounds[1:], strict=True))

    def skips(self) -> dict[int, int]:
        """``{first skipped cycle: how many}`` for each gap (the runner's ``skip`` argument)."""
        jumps = np.diff(self.cycles)
        return {int(self.cycles[i]) + 1: int(jumps[i]) - 1 for i in np.flatnonzero(jumps > 1)}

    def describe(self) -> str:
        """One line: how many cycles are missing, in how many gaps, the longest."""
        if self.skipped == 0:
            return "no gaps"
        longest = int(np.max(np.diff(self.cycles))) - 1
        return (f"{self.skipped} skipped cycle(s) of {1e3 * self.period:g} ms in {self.gaps} gap(s), the longest "
                f"{longest} cycle(s)")


def sample_grid(t: FloatArray, tolerance: float, *, name: str = "LOG") -> SampleGrid:
    """The period grid of the sample times ``t``, gaps of whole periods allowed.

    Parameters
    ----------
    t : (N,) sample times [s], N >= 2.
    tolerance : how far a step may be from a whole number of periods, relative to the period.
    name : the parameter a refusal names.

    Raises
    ------
    ParameterError
        ``t`` not finite, not increasing, or a step that is not a whole number of periods.

    Examples
    --------
    >>> g = sample_grid(np.array([0.0, 0.002, 0.004, 0.010, 0.012]), 1e-6)
    >>> round(g.period, 9), g.cycles.tolist(), g.skipped, g.segments(), g.skips()
    (0.002, [0, 1, 2, 5, 6], 2, [(0, 3), (3, 5)], {3: 2})
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or not np.all(np.isfinite(t)):
        raise ParameterError(name, "its time is not a finite vector of at least 2 samples")
    dt = np.diff(t)
    if not np.all(dt > 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise ParameterError(name, f"its time does not increase (t = {t[i]:g} s, then {t[i + 1]:g} s)")
    # the period from the single steps (the smallest ones), so that many gaps cannot shift it
    h0 = float(np.median(dt[dt <= 1.5 * dt.min()]))
    steps = np.rint(dt / h0)
    cycles = np.concatenate(([0], np.cumsum(steps))).astype(np.int64)
    h = float((t[-1] - t[0]) / cycles[-1])  # over the whole log: the grid's own period
    off = np.abs(dt - steps * h)
    if np.any(off > tolerance * h + 1e-9):
        i = int(np.argmax(off))
        raise ParameterError(name, f"its samples are not on a grid of one period (within {100 * tolerance:g} %; gaps of "
                                   f"whole periods are allowed): the step at t = {t[i]:g} s is {dt[i]:g} s, "
                                   f"{dt[i] / h:.3g} periods of {h:g} s; resample it onto an even grid first")
    return SampleGrid(h, cycles)
