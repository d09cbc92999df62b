"""Performance metrics of a run (the rows of the thesis's tables, and more).

Definitions, for a run over ``[0, T]`` with joint errors ``e_i(t)`` and commanded torques ``tau_i(t)``:

- ``ise[i]`` = integral of ``e_i(t)^2`` dt [rad^2 s] (Table 4.1 rows 1-2; trapezoidal rule);
- ``ist[i]`` = integral of ``tau_i(t)^2`` dt [N^2 m^2 s] of the *commanded* torque (Table 4.1 rows 3-4).
  In sampled mode the torque is held between samples, so the left-rectangle sum is exact;
  ``ist_applied`` is the same for the delivered torque ``Lambda tau``;
- ``rms_error_deg[i]`` = sqrt(mean of e_i^2), ``max_error_deg[i]`` = max |e_i|, in degrees;
- ``average_error_deg`` = (1/T) integral of ||e(t)||_2 dt in degrees: the time average of the norm of
  the joint error vector, our own figure; ``rms_norm_error_deg`` = sqrt((1/T) integral ||e||^2 dt).

The thesis's abstract quotes "average errors" of 2.816 (BAC) and 1.012 (PAC) "degrees"; they are the
mean over its five chapter 5 cases of ``ise[0] + ise[1]`` from Tables 5.1-5.5 (2.8167 and 1.0117),
i.e. rad^2 s, not degrees.  :func:`mean_summed_ise` computes that figure, for the thesis's tables and
for our runs alike.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray
from ..errors import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from ..simulation.result import SimulationResult


@dataclass(frozen=True)
class Metrics:
    ise: list[float]
    ist: list[float]
    ist_applied: list[float]
    rms_error_deg: list[float]
    max_error_deg: list[float]
    average_error_deg: float
    rms_norm_error_deg: float
    duration: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def held_integral(t: FloatArray, values: FloatArray) -> FloatArray:
    """Integral of a zero-order-held signal: sum of ``values[k] (t[k+1] - t[k])`` (column-wise)."""
    return np.sum(values[:-1] * np.diff(t)[:, None], axis=0)


def mean_summed_ise(ise_per_case: ArrayLike) -> float:
    """The thesis abstract's "average error": mean over cases of the summed joint error integrals.

    Parameters
    ----------
    ise_per_case : array_like, shape (cases, n)
        ``int e_i^2 dt`` [rad^2 s] per case (rows) and joint (columns).

    Returns
    -------
    float
        ``mean_k sum_i ise[k, i]`` [rad^2 s].

    Examples
    --------
    >>> mean_summed_ise([[0.1, 0.2], [0.3, 0.4]])
    0.5
    """
    values = np.asarray(ise_per_case, dtype=float)
    if values.ndim != 2 or values.size == 0:
        raise ParameterError("ise_per_case", f"must be a non-empty (cases, joints) array, got shape {values.shape}")
    return float(np.mean(np.sum(values, axis=1)))


def compute_metrics(result: SimulationResult) -> Metrics:
    t = result.t
    e = result.e
    duration = float(t[-1] - t[0])
    ise = np.trapezoid(e * e, t, axis=0)
    if result.mode == "sampled":
        ist = held_integral(t, result.tau**2)
        ist_app = held_integral(t, result.tau_applied**2)
    else:
        ist = np.trapezoid(result.tau**2, t, axis=0)
        ist_app = np.trapezoid(result.tau_applied**2, t, axis=0)
    e_deg = np.degrees(e)
    norm_deg = np.sqrt(np.sum(e_deg**2, axis=1))
    return Metrics(
        ise=ise.tolist(),
        ist=ist.tolist(),
        ist_applied=ist_app.tolist(),
        rms_error_deg=np.sqrt(np.trapezoid(e_deg**2, t, axis=0) / duration).tolist(),
        max_error_deg=np.max(np.abs(e_deg), axis=0).tolist(),
        average_error_deg=float(np.trapezoid(norm_deg, t) / duration),
        rms_norm_error_deg=float(np.sqrt(np.trapezoid(norm_deg**2, t) / duration)),
        duration=duration,
    )


def metrics_from_totals(totals: dict[str, Any]) -> Metrics:
    """The same metrics from what the sampled loop accumulated at every sample (``result.totals``):
    the trapezoidal error integrals, the held torque integrals, the peak errors and the integral of
    ``||e||``, whatever the trace's ``record_every``.  At ``record_every = 1`` they equal
    :func:`compute_metrics` of the trace to round-off (tested)."""
    duration = float(totals["duration"])
    ise = np.asarray(totals["ise"], dtype=float)
    to_deg = np.degrees(1.0)
    return Metrics(
        ise=ise.tolist(), ist=list(totals["ist"]), ist_applied=list(totals["ist_applied"]),
        rms_error_deg=(to_deg * np.sqrt(ise / duration)).tolist(),
        max_error_deg=np.degrees(np.asarray(totals["max_abs_error"], dtype=float)).tolist(),
        average_error_deg=float(to_deg * totals["error_norm_integral"] / duration),
        rms_norm_error_deg=float(to_deg * np.sqrt(np.sum(ise) / duration)),
        duration=duration,
    )
