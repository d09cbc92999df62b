"""Performance metrics of a run (the rows of the thesis's tables, and more).

Definitions, for a run over ``[0, T]`` with joint errors ``e_i(t)`` and commanded torques ``tau_i(t)``:

- ``ise[i]`` = integral of ``e_i(t)^2`` dt [rad^2 s] (Table 4.1 rows 1-2; trapezoidal rule);
- ``ist[i]`` = integral of ``tau_i(t)^2`` dt [N^2 m^2 s] of the *commanded* torque (Table 4.1 rows 3-4).
  In sampled mode the torque is held between samples, so the left-rectangle sum is exact;
  ``ist_applied`` is the same for the delivered torque ``Lambda tau``;
- ``rms_error_deg[i]`` = sqrt(mean of e_i^2), ``max_error_deg[i]`` = max |e_i|, in degrees;
- ``average_error_deg`` = (1/T) integral of ||e(t)||_2 dt in degrees: the time average of the norm of
  the joint error vector, our own figure; ``rms_norm_error_deg`` = sqrt((1/T) integral ||e||^2 dt).

**A window** (:func:`window_metrics`; the setting ``metrics_from`` of every scenario built on
:class:`~adaptarm.scenarios.blocks.SimulationBlock`): the same figures over the recorded samples at
``t >= t_start`` only, from the first of them, ``t_a``, to the run's last sample ``t_N``; the integrals
run over ``[t_a, t_N]`` and the means divide by ``t_N - t_a``.  In sampled mode ``t_a`` is the first
controller instant at or after ``t_start`` (at most one period later), which for a step fault at
``t_start`` is the first sample the faulty actuator acts on.  A window needs every sample in the
trace: its peak is read from the trace, and a trace kept every k-th sample would miss peaks.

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
    """The metrics of the whole recorded trace of ``result`` (definitions in the module's docstring)."""
    return _trace_metrics(result.t, result.e, result.tau, result.tau_applied, held=result.mode == "sampled")


def window_samples(t: FloatArray, t_start: float) -> int:
    """Index of the first sample of ``t`` at or after ``t_start`` (to round-off: a start written as
    ``7.3`` s finds the sample the loop computed as ``7300 * 0.001``); ``len(t)`` if none."""
    tol = 1e-9 * max(1.0, abs(float(t_start)))
    return int(np.searchsorted(t, float(t_start) - tol, side="left"))


def window_metrics(result: SimulationResult, t_start: float, name: str = "metrics_from") -> Metrics:
    """The metrics over the window ``t >= t_start`` of ``result`` (see the module's docstring).

    Parameters
    ----------
    result : SimulationResult
        A run whose trace holds every sample (sampled mode: ``record_every = 1``).
    t_start : float
        Start of the window [s], ``0 <= t_start``, at least one sample before the run's end.
    name : str
        The setting named by a refusal.

    Returns
    -------
    Metrics
        The window's metrics; ``duration`` is ``t_N - t_a`` [s].

    Raises
    ------
    ParameterError
        ``t_start`` not a finite number >= 0, a window with fewer than two samples, or a trace
        recorded every k-th sample (k > 1), whose peaks between the kept samples are unknown.
    """
    if isinstance(t_start, bool) or not isinstance(t_start, (int, float, np.floating)) or not np.isfinite(t_start) \
            or t_start < 0:
        raise ParameterError(name, f"must be a finite time >= 0 [s], got {t_start!r}")
    coarse = coarse_recording(result.meta.get("options") or {})
    if coarse is not None:
        raise ParameterError(name, f"a window needs every controller sample in the trace, and {coarse}: its peak error "
                                   "between the kept samples is unknown")
    t = result.t
    first = window_samples(t, t_start)
    if t.shape[0] - first < 2:
        raise ParameterError(name, f"the window from {float(t_start):g} s holds {max(0, t.shape[0] - first)} recorded "
                                   f"sample(s) of a run that ends at {float(t[-1]):g} s; it needs at least 2")
    return _trace_metrics(t[first:], result.e[first:], result.tau[first:], result.tau_applied[first:],
                          held=result.mode == "sampled")


def coarse_recording(options: dict[str, Any]) -> str | None:
    """Why a run with these simulation options (``SimulationOptions.model_dump()``) records fewer
    samples than its controller computes, or None: ``record_every > 1``, or in continuous mode a
    ``record_dt`` longer than ``1/rate_hz``."""
    every = int(options.get("record_every") or 1)
    if every > 1:
        return f"record_every = {every} keeps every {every}th sample only (set record_every = 1)"
    record_dt, rate = options.get("record_dt"), options.get("rate_hz")
    if options.get("mode") == "continuous" and record_dt is not None and rate and record_dt * rate > 1 + 1e-9:
        return f"record_dt = {record_dt:g} s is longer than 1/rate_hz = {1 / rate:g} s (leave record_dt unset)"
    return None


def _trace_metrics(t: FloatArray, e: FloatArray, tau: FloatArray, tau_applied: FloatArray, *, held: bool) -> Metrics:
    """The metrics of one stretch of trace: trapezoidal error integrals, torque integrals held
    (sampled mode) or trapezoidal (continuous mode), peaks over its samples."""
    duration = float(t[-1] - t[0])
    ise = np.trapezoid(e * e, t, axis=0)
    if held:
        ist = held_integral(t, tau**2)
        ist_app = held_integral(t, tau_applied**2)
    else:
        ist = np.trapezoid(tau**2, t, axis=0)
        ist_app = np.trapezoid(tau_applied**2, t, axis=0)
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
