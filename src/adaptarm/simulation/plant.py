"""Plant-side layers of a sampled-data run: sensing and joint limits."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .._kernel import kernel
from .._validation import FloatArray, as_positive_scalar, as_vector, check_bounds


@kernel
def quantise(q: FloatArray, step: float) -> FloatArray:
    """Round to the encoder resolution ``step`` (no rounding when ``step == 0``)."""
    if step == 0.0:
        return q.copy()
    return np.round(q / step) * step


@kernel
def joint_stops(z: FloatArray, lower: FloatArray, upper: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Clamp q to ``[lower, upper]`` and drop the outward velocity; 1 per joint on a stop."""
    n = lower.shape[0]
    out = z.copy()
    on = np.zeros(n)
    for i in range(n):
        if out[i] <= lower[i]:
            out[i] = lower[i]
            out[n + i] = max(out[n + i], 0.0)
            on[i] = 1.0
        elif out[i] >= upper[i]:
            out[i] = upper[i]
            out[n + i] = min(out[n + i], 0.0)
            on[i] = 1.0
    return out, on


@dataclass(frozen=True)
class Sensor:
    """What the controller measures.

    ``counts_per_rev``: encoder quantisation of the angle (QArm: 4096, 12-bit absolute), ``None`` = exact.
    ``velocity``: ``"speed"`` (the servo's speed channel, taken as exact) or ``"difference"``
    (backward difference of the quantised angle through a first-order low-pass of ``cutoff_hz``).
    """

    counts_per_rev: int | None = 4096
    velocity: Literal["speed", "difference"] = "speed"
    cutoff_hz: float = 50.0

    def __post_init__(self) -> None:
        if self.counts_per_rev is not None and int(self.counts_per_rev) < 2:
            from ..errors import ParameterError

            raise ParameterError("counts_per_rev", f"must be >= 2, got {self.counts_per_rev}")
        if self.velocity not in ("speed", "difference"):
            from ..errors import ParameterError

            raise ParameterError("velocity", f"must be 'speed' or 'difference', got {self.velocity!r}")
        as_positive_scalar("cutoff_hz", self.cutoff_hz)

    def init(self, q0: FloatArray) -> FloatArray:
        """State: previous quantised angle and filtered velocity."""
        return np.concatenate((self.quantise(q0), np.zeros_like(q0)))

    @property
    def step(self) -> float:
        return 0.0 if self.counts_per_rev is None else 2.0 * np.pi / self.counts_per_rev

    def quantise(self, q: FloatArray) -> FloatArray:
        return quantise(q, self.step)

    def measure(self, state: FloatArray, q: FloatArray, dq: FloatArray, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = q.shape[0]
        q_m = self.quantise(q)
        if self.velocity == "speed":
            return q_m, dq.copy(), np.concatenate((q_m, dq))
        alpha = np.exp(-2.0 * np.pi * self.cutoff_hz * h)
        raw = (q_m - state[:n]) / h
        filtered = alpha * state[n:] + (1.0 - alpha) * raw
        return q_m, filtered, np.concatenate((q_m, filtered))

    def describe(self) -> dict[str, Any]:
        return {"counts_per_rev": self.counts_per_rev, "velocity": self.velocity, "cutoff_hz": self.cutoff_hz}


class JointLimits:
    """Mechanical stops: an angle that reaches its range stays there and loses its outward velocity."""

    def __init__(self, lower: ArrayLike, upper: ArrayLike) -> None:
        self.lower = as_vector("joint_lower", lower)
        self.upper = as_vector("joint_upper", upper, self.lower.shape[0])
        check_bounds("joint_lower", self.lower, "joint_upper", self.upper, floor=None)

    def apply(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(state with stops enforced, 1 per joint that is on a stop)."""
        return joint_stops(z, self.lower, self.upper)

    def describe(self) -> dict[str, Any]:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist()}
