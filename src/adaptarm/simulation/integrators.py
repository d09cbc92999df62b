"""Fixed-step integrators (pure functions)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .._kernel import kernel
from .._validation import FloatArray


@kernel
def rk4_step(f: Callable[..., FloatArray], t: float, x: FloatArray, h: float, *args: Any) -> FloatArray:
    """One classical fourth-order Runge-Kutta step of ``dx/dt = f(t, x, *args)``."""
    k1 = f(t, x, *args)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1, *args)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2, *args)
    k4 = f(t + h, x + h * k3, *args)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
