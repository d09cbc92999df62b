"""Input validation used by every public constructor.

The helpers turn scalars, sequences and diagonal matrices into validated 1-D float arrays and raise
:class:`~adaptarm.errors.ParameterError` naming the parameter when the input does not fit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

FloatArray = NDArray[np.float64]


def reject_bool(name: str, value: Any) -> None:
    """Booleans are not numbers here (``kn=True`` is a mistake, not 1.0)."""
    items = value if isinstance(value, (list, tuple)) else [value]
    if any(isinstance(v, (bool, np.bool_)) for v in items) or (isinstance(value, np.ndarray) and value.dtype == bool):
        raise ParameterError(name, f"expected numbers, not booleans (got {value!r})")
    if any(isinstance(v, (complex, np.complexfloating)) for v in items) or (
            isinstance(value, np.ndarray) and np.iscomplexobj(value)):
        # NumPy would drop the imaginary part with only a warning: a gain is a real number
        raise ParameterError(name, f"expected real numbers, got complex ones ({value!r})")


def as_vector(name: str, value: ArrayLike, size: int | None = None) -> FloatArray:
    """Return ``value`` as a finite, non-empty 1-D float array, broadcasting a scalar to ``size``."""
    reject_bool(name, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"expected numbers, got {value!r}") from exc
    if arr.ndim == 0:
        if size is None:
            arr = arr.reshape(1)
        else:
            arr = np.full(size, float(arr))
    elif arr.ndim != 1:
        raise ParameterError(name, f"expected a vector, got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ParameterError(name, f"expected {size} entries, got {arr.shape[0]}")
    if arr.shape[0] == 0:
        raise ParameterError(name, "expected at least one entry, got none")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"entries must be finite, got {arr.tolist()}")
    return arr.copy()


def as_diagonal(name: str, value: ArrayLike, size: int, *, positive: bool = True) -> FloatArray:
    """Return the diagonal of a gain given as a scalar, a vector or a diagonal matrix.

    Off-diagonal entries of a matrix must be zero: the control laws of the thesis use diagonal gains.
    """
    reject_bool(name, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"expected numbers, got {value!r}") from exc
    if arr.ndim == 2:
        if arr.shape != (size, size):
            raise ParameterError(name, f"expected a {size}x{size} matrix, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ParameterError(name, "entries must be finite")
        off = arr - np.diag(np.diag(arr))
        if np.any(off != 0.0):
            raise ParameterError(name, "must be diagonal (off-diagonal entries must be 0)")
        arr = np.diag(arr).copy()
    diag = as_vector(name, arr, size)
    if positive and np.any(diag <= 0.0):
        raise ParameterError(name, f"entries must be > 0, got {diag.tolist()}")
    return diag


def as_positive_scalar(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float that is > 0 (or >= 0 with ``allow_zero``)."""
    reject_bool(name, value)
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"expected a number, got {value!r}") from exc
    if not np.isfinite(x):
        raise ParameterError(name, f"must be finite, got {x}")
    if allow_zero and x < 0.0:
        raise ParameterError(name, f"must be >= 0, got {x}")
    if not allow_zero and x <= 0.0:
        raise ParameterError(name, f"must be > 0, got {x}")
    return x


def check_bounds(
    lower_name: str, lower: FloatArray, upper_name: str, upper: FloatArray, *, floor: float | None
) -> None:
    """Check ``floor < lower < upper`` component-wise (``floor`` may be None)."""
    if floor is not None and np.any(lower <= floor):
        raise ParameterError(lower_name, f"must be > {floor} (so that I + delta stays invertible), got {lower.tolist()}")
    if np.any(lower >= upper):
        raise ParameterError(
            lower_name, f"must be < {upper_name} component-wise, got {lower.tolist()} vs {upper.tolist()}"
        )


def check_within(name: str, value: FloatArray, lower: FloatArray, upper: FloatArray, *, strict: bool) -> None:
    """Check that ``value`` lies inside ``[lower, upper]`` (or the open interval if ``strict``)."""
    bad = (value <= lower) | (value >= upper) if strict else (value < lower) | (value > upper)
    if np.any(bad):
        kind = "open interval" if strict else "interval"
        raise ParameterError(
            name, f"must lie in the {kind} ({lower.tolist()}, {upper.tolist()}) component-wise, got {value.tolist()}"
        )


def check_model(name: str, model: Any) -> None:
    """``model`` must be a model (something with ``n_joints`` and kernels), not None or a string."""
    from .models.base import KernelModel

    if not isinstance(model, KernelModel):
        raise ParameterError(name, f"expected a model (e.g. adaptarm.models.two_link_imi()), got {type(model).__name__}")
