"""The ``kernel`` decorator: marks a pure function that compiled engines may call.

With numba installed it is :func:`numba.extending.register_jitable`, which leaves the function an
ordinary Python function but lets nopython-compiled code call it (and compile it on first use).
Without numba it changes nothing, so numba stays an optional dependency.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable[..., object])

# numba is found, not imported: importing it costs about 0.3 s, which a command that never compiles
# (``--help``, a Python-engine run, a report) should not pay
HAVE_NUMBA = importlib.util.find_spec("numba") is not None
_pending: list[Callable[..., object]] = []
_registered = False


def kernel(fn: F) -> F:
    """Register ``fn`` as callable from numba-compiled code (identity without numba).

    Registration happens when numba is first needed (:func:`enable_numba`, which the compiled engine
    calls); a kernel defined after that is registered at once.
    """
    if HAVE_NUMBA:
        if _registered:
            from numba.extending import register_jitable

            register_jitable(fn)
        else:
            _pending.append(fn)
    return fn


def enable_numba() -> bool:
    """Import numba and register every :func:`kernel` with it; False without numba.

    The compiled engine calls this before it compiles.  Call it yourself before ``numba.njit`` compiles
    code of your own that calls adaptarm's kernels.
    """
    global _registered
    if not HAVE_NUMBA:
        return False
    if not _registered:
        from numba.extending import register_jitable

        _define_overloads()
        for fn in _pending:
            register_jitable(fn)
        _pending.clear()
        _registered = True
    return True


def matvec(a, x):  # type: ignore[no-untyped-def]
    """``a @ x`` for a matrix and a vector.  Compiled code gets a written-out loop instead of numba's
    BLAS call, whose fixed cost dominates for the few-joint matrices of a manipulator (the
    test-suite checks both against each other)."""
    return a @ x


def rmatvec(a, x):  # type: ignore[no-untyped-def]
    """``a.T @ x`` (see :func:`matvec`)."""
    return a.T @ x


def _define_overloads() -> None:
    """The compiled forms of :func:`matvec` and :func:`rmatvec`."""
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
