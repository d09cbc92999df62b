"""The ``kernel`` decorator: marks a pure function that compiled engines may call.

With numba installed it is :func:`numba.extending.register_jitable`, which leaves the function an
ordinary Python function but lets nopython-compiled code call it (and compile it on first use).
Without numba it changes nothing, so numba stays an optional dependency.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable[..., object])

try:  # pragma: no cover - exercised by whichever environment runs the tests
    from numba.extending import register_jitable as _register
except ImportError:  # pragma: no cover
    _register = None


def kernel(fn: F) -> F:
    """Register ``fn`` as callable from numba-compiled code (identity without numba)."""
    if _register is None:
        return fn
    _register(fn)
    return fn


HAVE_NUMBA = _register is not None
