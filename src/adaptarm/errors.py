"""Exception types shared by the whole package.

Every error raised for bad input is a :class:`ParameterError` (a ``ValueError``) whose message names
the offending parameter and the allowed range, so the command line can print it and exit 2.
"""

from __future__ import annotations


class ParameterError(ValueError):
    """A parameter is outside its allowed range or has the wrong shape."""

    def __init__(self, name: str, message: str) -> None:
        self.parameter = name
        self.message = message
        super().__init__(f"{name}: {message}")


class SimulationDiverged(RuntimeError):
    """A simulated signal became non-finite or left its configured bound."""

    def __init__(self, time: float, signal: str, value: float, bound: float) -> None:
        self.time = float(time)
        self.signal = signal
        self.value = float(value)
        self.bound = float(bound)
        super().__init__(
            f"simulation diverged at t = {self.time:.6g} s: {signal} = {self.value:.6g} "
            f"(allowed |value| <= {self.bound:.6g} and finite)"
        )


class ResultInvalid(RuntimeError):
    """A run completed but its result cannot be trusted: a metric is not finite, or a bounded estimate
    left its bounds (or reached -1, where I + delta_hat is singular).  The message says which."""


class GainConditionWarning(UserWarning):
    """The gains violate the sufficient stability condition (3.37)."""
