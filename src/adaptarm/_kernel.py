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


def matvec(a, x):  # type: ignore[no-untyped-def]
    """``a @ x`` for a matrix and a vector.  Compiled code gets a written-out loop instead of numba's
    BLAS call, whose fixed cost dominates for the few-joint matrices of a manipulator (the
    test-suite checks both against each other)."""
    return a @ x


def rmatvec(a, x):  # type: ignore[no-untyped-def]
    """``a.T @ x`` (see :func:`matvec`)."""
    return a.T @ x


if _register is not None:  # pragma: no branch
    import numpy as _np
    from numba.extending import overload as _overload

    @_overload(matvec)
    def _matvec_compiled(a, x):  # type: ignore[no-untyped-def]
        def impl(a, x):  # type: ignore[no-untyped-def]
            out = _np.zeros(a.shape[0])
            for i in range(a.shape[0]):
                for j in range(a.shape[1]):
                    out[i] += a[i, j] * x[j]
            return out

        return impl

    @_overload(rmatvec)
    def _rmatvec_compiled(a, x):  # type: ignore[no-untyped-def]
        def impl(a, x):  # type: ignore[no-untyped-def]
            out = _np.zeros(a.shape[1])
            for i in range(a.shape[0]):
                for j in range(a.shape[1]):
                    out[j] += a[i, j] * x[i]
            return out

        return impl
