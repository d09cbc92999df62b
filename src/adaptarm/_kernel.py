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


_INTO_FORMS: dict[Callable[..., object], Callable[..., object]] = {}


def with_into_form(into: Callable[..., object]) -> Callable[[F], F]:
    """Declare ``into`` the allocation-free form of the decorated (pure) kernel.

    ``into`` takes the pure kernel's arguments followed by the arrays its results are written into
    (``pac_law(params, x, e, de, yd) -> (tau, dx)`` and ``pac_law_into(params, x, e, de, yd, tau, dx)``)
    and must compute exactly what the pure kernel returns: the built-in pure kernels allocate their
    outputs and call their into-form, so that each equation exists once.  The compiled loop calls the
    into-form of the very function a component names as its kernel (:func:`into_form_of`), so a
    component that replaces a kernel never runs its parent's into-form; a kernel without one is called
    and its result copied.
    """

    def declare(pure: F) -> F:
        _INTO_FORMS[pure] = into
        return pure

    return declare


def into_form_of(pure: object) -> Callable[..., object] | None:
    """The allocation-free form declared for the kernel ``pure`` by :func:`with_into_form`, or None."""
    try:
        return _INTO_FORMS.get(pure)  # type: ignore[arg-type]
    except TypeError:  # an unhashable stand-in for a kernel: none declared
        return None


def borrow(value):  # type: ignore[no-untyped-def]
    """``value`` itself; in compiled code, the same arrays (any nesting of tuples and named tuples of
    them) as borrowed references, which numba does not reference-count.

    Every array that compiled code passes to a function or binds to a variable costs it two atomic
    reference-count updates (about 5 ns each); in the sampled-data loop, whose kernels pass their
    parameters down several calls per sample, they were more than half of its time.  A borrowed array
    costs nothing, and is valid only while its owner lives: the loop borrows the arguments its caller
    holds for the whole call (its parameters), never an array it allocates or returns.
    """
    return value


def _define_overloads() -> None:
    """The compiled forms of :func:`matvec`, :func:`rmatvec` and :func:`borrow`."""
    import numpy as _np
    from numba.core import cgutils as _cgutils
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic
    from numba.extending import overload as _overload

    def borrowed_value(context, builder, ty, value):  # type: ignore[no-untyped-def]
        if isinstance(ty, _types.Array):  # the same array struct with no meminfo (and no parent object)
            array = context.make_array(ty)(context, builder, value=value)
            array.meminfo = _cgutils.get_null_value(array.meminfo.type)
            array.parent = _cgutils.get_null_value(array.parent.type)
            return array._getvalue()
        if isinstance(ty, _types.BaseTuple):
            out = value
            for i, member in enumerate(ty):
                out = builder.insert_value(out, borrowed_value(context, builder, member, builder.extract_value(value, i)), i)
            return out
        return value

    @_intrinsic
    def _borrow(typingctx, value):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return borrowed_value(context, builder, signature.args[0], args[0])

        return value(value), codegen

    @_overload(borrow)
    def _borrow_compiled(value):  # type: ignore[no-untyped-def]
        return lambda value: _borrow(value)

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
