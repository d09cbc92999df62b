"""Arithmetic the interval form of X runs on: python-flint's ``arb`` balls, forward-mode derivatives,
and a rigorous upper bound of a ball matrix's spectral norm.

One piece of code per arm (:mod:`adaptarm.certify.two_link`, :mod:`adaptarm.certify.tree`) computes X, and
it runs unchanged on four kinds of number, chosen by the ``ops`` object passed to it (``cos``, ``sin``,
``tanh_over`` for the smooth Coulomb friction, ``rational`` for exact constants):

- :data:`FLOAT`: floats or NumPy arrays (the point values the tests compare with
  :func:`adaptarm.analysis.lyapunov.auxiliary_term`, and vectorised heuristics);
- :data:`ARB`: ``arb`` balls, each operation's result a ball containing every exact result for any
  points of its operands (python-flint: "rigorous error tracking"), so X evaluated on boxes encloses X's
  range over them;
- :class:`Dual` wrapping either: a value with its gradient with respect to chosen inputs, carried
  through ``+``, ``-``, ``*``, ``cos`` and ``sin`` by the chain rule.  On balls the gradient's balls
  enclose the derivative at every point of the box (each derivative is itself a composition of ball
  operations); Duals nest by ``level`` (second derivatives, for the mean value form of J);
- :data:`POLY`: exact rational polynomials (``fmpq_mpoly``) in which the cosines and sines of the desired
  angles (and ``tanh(dqd_i / w)``, given as symbols) are free symbols, to prove an identity for every
  desired state at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

import numpy as np
from flint import arb, fmpq, fmpq_mpoly_ctx

from .._validation import FloatArray


class Dual:
    """A value and its gradient (a tuple, one entry per input): forward-mode differentiation.

    The entries may be floats, arrays or ``arb`` balls; a constant operand is any non-Dual number.
    Duals nest (derivatives of derivatives) by ``level``: a Dual of a higher level treats one of a
    lower level as a constant of its own arithmetic (its value and gradient entries may be such
    Duals), so two differentiations never mix their inputs.
    """

    __slots__ = ("v", "g", "level")
    __array_ufunc__ = None  # an array operand defers to Dual's own (reflected) operators, not an object array

    def __init__(self, v: Any, g: tuple[Any, ...], level: int = 0) -> None:
        self.v = v
        self.g = g
        self.level = level

    def _outer(self, other: Any) -> bool:
        """Whether ``other`` is a Dual of a higher level (this one is then a constant of its arithmetic)."""
        return isinstance(other, Dual) and other.level > self.level

    def _same(self, other: Any) -> bool:
        return isinstance(other, Dual) and other.level == self.level

    def __add__(self, other: Any) -> Dual:
        if self._same(other):
            return Dual(self.v + other.v, tuple(a + b for a, b in zip(self.g, other.g, strict=True)), self.level)
        if self._outer(other):
            return other.__add__(self)
        return Dual(self.v + other, self.g, self.level)

    __radd__ = __add__

    def __neg__(self) -> Dual:
        return Dual(-self.v, tuple(-a for a in self.g), self.level)

    def __sub__(self, other: Any) -> Dual:
        if self._same(other):
            return Dual(self.v - other.v, tuple(a - b for a, b in zip(self.g, other.g, strict=True)), self.level)
        if self._outer(other):
            return other.__rsub__(self)
        return Dual(self.v - other, self.g, self.level)

    def __rsub__(self, other: Any) -> Dual:
        return Dual(other - self.v, tuple(-a for a in self.g), self.level)

    def __mul__(self, other: Any) -> Dual:
        if self._same(other):
            u, v = self.v, other.v
            return Dual(u * v, tuple(u * b + v * a for a, b in zip(self.g, other.g, strict=True)), self.level)
        if self._outer(other):
            return other.__mul__(self)
        return Dual(self.v * other, tuple(a * other for a in self.g), self.level)

    __rmul__ = __mul__


def variables(values: Sequence[Any], zero: Any, one: Any, level: int = 0) -> list[Dual]:
    """Independent inputs: ``values[k]`` with the unit gradient ``e_k`` (of the given nesting ``level``)."""
    m = len(values)
    return [Dual(v, tuple(one if j == k else zero for j in range(m)), level) for k, v in enumerate(values)]


class _Ops:
    """``cos`` and ``sin`` for one kind of number (and a Dual of it), plus how constants enter."""

    name = "ops"

    def _cos(self, x: Any) -> Any:
        raise NotImplementedError

    def _sin(self, x: Any) -> Any:
        raise NotImplementedError

    def cos(self, x: Any) -> Any:
        if isinstance(x, Dual):  # the value may itself be a Dual (nested): recurse
            s = self.sin(x.v)
            return Dual(self.cos(x.v), tuple(-(s * a) for a in x.g), x.level)
        return self._cos(x)

    def sin(self, x: Any) -> Any:
        if isinstance(x, Dual):
            c = self.cos(x.v)
            return Dual(self.sin(x.v), tuple(c * a for a in x.g), x.level)
        return self._sin(x)

    def const(self, x: float) -> Any:
        return x

    def rational(self, x: Fraction) -> Any:
        """The exact rational ``x`` in this arithmetic (rounded to a float by :data:`FLOAT`, enclosed by a
        ball by :data:`ARB`, exact in :data:`POLY`)."""
        return float(x)

    def _tanh_over(self, x: Any, width: Fraction) -> Any:
        raise NotImplementedError

    def tanh_over(self, x: Any, width: Fraction) -> Any:
        """``tanh(x / width)`` (the smooth Coulomb friction of the tree models), ``width > 0``."""
        if isinstance(x, Dual):
            t = self.tanh_over(x.v, width)
            slope = (1 - t * t) * self.rational(1 / width)  # d tanh(x / w) / dx = (1 - tanh^2) / w
            return Dual(t, tuple(slope * a for a in x.g), x.level)
        return self._tanh_over(x, width)


class _FloatOps(_Ops):
    name = "float"

    def _cos(self, x: Any) -> Any:
        return np.cos(x)

    def _sin(self, x: Any) -> Any:
        return np.sin(x)

    def _tanh_over(self, x: Any, width: Fraction) -> Any:
        return np.tanh(x / float(width))


class _ArbOps(_Ops):
    name = "arb"

    def _cos(self, x: Any) -> Any:
        return x.cos()

    def _sin(self, x: Any) -> Any:
        return x.sin()

    def const(self, x: float) -> Any:
        return arb(float(x))  # a float is exact as a ball

    def rational(self, x: Fraction) -> Any:
        return arb(fmpq(x.numerator, x.denominator))  # a ball containing the exact rational

    def _tanh_over(self, x: Any, width: Fraction) -> Any:
        return (x / self.rational(width)).tanh()


class AngleSymbol:
    """The desired angle in exact polynomial arithmetic: only its cosine and sine are used, as the
    free symbols ``c`` and ``s`` (subtracting an exact zero error leaves it unchanged)."""

    def __init__(self, c: Any, s: Any) -> None:
        self.c, self.s = c, s

    def __sub__(self, other: Any) -> AngleSymbol:
        if other != 0:
            raise ValueError("the exact identity check evaluates X at e = 0 only")
        return self


class _PolyOps(_Ops):
    """Exact polynomials; ``tanh(x / width)`` is a free symbol where ``tanh_symbols`` names one for ``x``
    (``(x, width, symbol)`` triples: the same symbol wherever the same function of the same velocity
    appears, so an identity proved with it holds whatever value the function takes)."""

    name = "fmpq_mpoly"

    def __init__(self, tanh_symbols: Sequence[tuple[Any, Fraction, Any]] = ()) -> None:
        self.tanh_symbols = tuple(tanh_symbols)

    def _cos(self, x: Any) -> Any:
        return x.c

    def _sin(self, x: Any) -> Any:
        return x.s

    def const(self, x: float) -> Any:
        f = Fraction(float(x))  # the float's exact rational value
        return fmpq(f.numerator, f.denominator)

    def rational(self, x: Fraction) -> Any:
        return fmpq(x.numerator, x.denominator)

    def _tanh_over(self, x: Any, width: Fraction) -> Any:
        for arg, w, symbol in self.tanh_symbols:
            if w == width and arg == x:
                return symbol
        raise ValueError("tanh of a polynomial has no exact form: give it a symbol (tanh_symbols)")

    def with_tanh_symbols(self, tanh_symbols: Sequence[tuple[Any, Fraction, Any]]) -> _PolyOps:
        """A copy whose ``tanh(x / width)`` is the given symbol for each ``(x, width, symbol)``."""
        return _PolyOps(tanh_symbols)


FLOAT = _FloatOps()
ARB = _ArbOps()
POLY = _PolyOps()


def poly_ring(names: Sequence[str]) -> Any:
    """An ``fmpq_mpoly`` context over ``names`` (lexicographic order)."""
    return fmpq_mpoly_ctx.get(tuple(names), "lex")


def ball(lo: float, hi: float) -> arb:
    """A ball containing ``[lo, hi]`` (the union of the two exact endpoints)."""
    a, b = arb(float(lo)), arb(float(hi))
    return a if lo == hi else a.union(b)


def upper(x: arb) -> float:
    """A float >= every point of ``x`` (arb's upper bound is rounded towards +inf at 53 bits, so
    exact as a float; the next float up guards against a precision above 53 bits)."""
    u = x.upper()
    value = float(u)
    return value if u.is_exact() and arb(value) == u else math.nextafter(value, math.inf)


def _cholesky_positive(s: list[list[arb]]) -> bool:
    """True only if the symmetric ball matrix ``s`` is positive definite for every matrix in it:
    Cholesky in ball arithmetic with every pivot's ball above 0."""
    n = len(s)
    low: list[list[arb]] = [[arb(0)] * n for _ in range(n)]
    for j in range(n):
        d = s[j][j] - sum((low[j][k] * low[j][k] for k in range(j)), arb(0))
        if not d > 0:
            return False
        low[j][j] = d.sqrt()
        for i in range(j + 1, n):
            low[i][j] = (s[i][j] - sum((low[i][k] * low[j][k] for k in range(j)), arb(0))) / low[j][j]
    return True


def spectral_norm_upper(entries: Sequence[Sequence[arb]]) -> float:
    """A float >= ``||A||_2`` for every matrix ``A`` inside the ball matrix ``entries`` (n x m).

    ``A = C + D`` with ``C`` the exact midpoints and ``|D_ij| <= rad_ij``, so ``||A||_2 <= ||C||_2 +
    ||rad||_F``.  ``||C||_2^2 = lambda_max(C C^T) <= t`` is proved by showing ``t I - C C^T`` positive
    definite (:func:`_cholesky_positive`) for a ``t`` just above NumPy's estimate; if that fails
    (it should not) the Frobenius norm of ``C``, always an upper bound, is used.
    """
    rows = [[x.mid() for x in row] for row in entries]
    rad2 = arb(0)
    for row in entries:
        for x in row:
            r = x.rad()
            rad2 += r * r
    c = np.array([[float(x) for x in row] for row in rows])  # midpoints are 53-bit: exact
    n = c.shape[0]
    cct = [[sum((rows[i][k] * rows[j][k] for k in range(c.shape[1])), arb(0)) for j in range(n)] for i in range(n)]
    estimate = float(np.linalg.eigvalsh(c @ c.T)[-1]) if c.size else 0.0
    t = None
    for factor in (1e-12, 1e-9, 1e-6):
        candidate = arb(estimate * (1.0 + factor) + 1e-300)
        shifted = [[(candidate if i == j else arb(0)) - cct[i][j] for j in range(n)] for i in range(n)]
        if _cholesky_positive(shifted):
            t = candidate
            break
    if t is None:
        t = sum((cct[i][i] for i in range(n)), arb(0))  # trace = ||C||_F^2 >= lambda_max
    return upper(t.sqrt() + rad2.sqrt())


def sigma_max(matrix: FloatArray) -> float:
    """The largest singular value of a float matrix (not rigorous: heuristics and sampled bounds)."""
    return float(np.linalg.norm(matrix, 2))


def lower(x: arb) -> float:
    """A float <= every point of ``x`` (the mirror of :func:`upper`)."""
    return -upper(-x)


def symmetric_min_eigen_lower(entries: Sequence[Sequence[arb]]) -> float:
    """A float <= ``lambda_min(A)`` for every symmetric matrix ``A`` inside the ball matrix ``entries`` (n x n).

    Only the upper triangle is read (``A`` is symmetric).  ``A = C + D`` with ``C`` the exact midpoints
    and ``D`` symmetric, ``|D_ij| <= rad_ij``, so by Weyl's inequality ``lambda_min(A) >= lambda_min(C) -
    ||D||_2 >= lambda_min(C) - ||rad||_F``.  ``lambda_min(C) >= t`` is proved by showing ``C - t I``
    positive definite (:func:`_cholesky_positive`) for a ``t`` just below NumPy's estimate; if no such
    ``t`` is proved, ``-inf`` (no claim) is returned.
    """
    n = len(entries)
    mids = [[entries[min(i, j)][max(i, j)].mid() for j in range(n)] for i in range(n)]
    rad2 = arb(0)
    for i in range(n):
        for j in range(n):
            r = entries[min(i, j)][max(i, j)].rad()
            rad2 += r * r
    c = np.array([[float(x) for x in row] for row in mids])  # midpoints are 53-bit: exact
    estimate = float(np.linalg.eigvalsh(c)[0])
    for factor in (1e-12, 1e-9, 1e-6, 1e-3):
        t = arb(estimate - factor * max(abs(estimate), 1e-300) - 1e-300)
        shifted = [[mids[i][j] - (t if i == j else arb(0)) for j in range(n)] for i in range(n)]
        if _cholesky_positive(shifted):
            return lower(t - rad2.sqrt())
    return -math.inf
