"""Fixed-step integrators (pure functions)."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from .._kernel import kernel
from .._validation import FloatArray

Step = Callable[..., FloatArray]


def rk4_into(f: Callable[..., None]) -> Callable[..., None]:
    """The classical fourth-order Runge-Kutta step of ``dx/dt = f(t, x, *args)``, in place.

    ``f(t, x, out, *args)`` writes ``dx/dt`` into ``out``; the step ``step(t, x, h, work, *args)``
    advances ``x`` by ``h`` in place, with ``work`` (5 rows of ``len(x)``: the four slopes and the
    stage state) allocated once by the caller, so that a step allocates nothing of its own.
    """

    def step(t: float, x: FloatArray, h: float, work: FloatArray, *args: Any) -> None:
        k1, k2, k3, k4, y = work[0], work[1], work[2], work[3], work[4]
        m = x.shape[0]
        half = 0.5 * h
        f(t, x, k1, *args)
        for i in range(m):
            y[i] = x[i] + half * k1[i]
        f(t + half, y, k2, *args)
        for i in range(m):
            y[i] = x[i] + half * k2[i]
        f(t + half, y, k3, *args)
        for i in range(m):
            y[i] = x[i] + h * k3[i]
        f(t + h, y, k4, *args)
        sixth = h / 6.0
        for i in range(m):
            x[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    return step


def rk4(f: Callable[..., FloatArray]) -> Step:
    """The same step for ``f(t, x, *args)`` that returns ``dx/dt``, returning the new state."""
    inplace = rk4_into(_writing(f))

    def step(t: float, x: FloatArray, h: float, *args: Any) -> FloatArray:
        out = np.array(x, dtype=float)
        inplace(t, out, h, np.empty((5, out.shape[0])), *args)
        return out

    return step


def _writing(f: Callable[..., FloatArray]) -> Callable[..., None]:
    def into(t: float, x: FloatArray, out: FloatArray, *args: Any) -> None:
        out[:] = f(t, x, *args)

    return into


def rk4_step(f: Callable[..., FloatArray], t: float, x: FloatArray, h: float, *args: Any) -> FloatArray:
    """One classical fourth-order Runge-Kutta step of ``dx/dt = f(t, x, *args)``."""
    return rk4(f)(t, x, h, *args)


@lru_cache(maxsize=64)
def rk4_into_for(f: Callable[..., None]) -> Callable[..., None]:
    """:func:`rk4_into` as a kernel bound to ``f``, for compiled code: it calls ``f`` directly, which
    numba can cache on disk (a function passed as an argument value it cannot)."""
    return kernel(rk4_into(f))
