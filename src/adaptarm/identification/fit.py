"""Least-squares identification of a model's parameters, friction and control effectiveness from a log.

The inverse dynamics are linear in the parameters: ``tau = Y(q, dq, ddq) phi + F(dq) + J_r ddq``.
From a log (any :class:`~adaptarm.simulation.result.SimulationResult`: a hardware run, a simulation
trace, an imported file):

1. ``q`` passes through a zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``: no lag);
   ``dq`` is the log's, filtered the same way, and ``ddq`` its gradient (or both from ``q``); the regressor is evaluated on them, and its
   columns and the torque then pass through the same filter ("parallel filtering": ``tau_f = Y_f phi``
   holds for the filtered signals, the Coulomb column's switching included); the filter's edge
   transients are cut off.  A log with skipped cycles (gaps of whole periods in its time: a paced
   run's missed deadlines) goes through this step one stretch between gaps at a time, so that no
   filter or difference spans a gap, and each stretch loses its edges;
2. the filtered samples are decimated to about twice the cutoff, so that the residuals of the
   kept rows are close to independent (filtered noise is correlated over ``1 / (2 cutoff)``), which
   the confidence intervals assume;
3. the regressor is stacked with one column per viscous, Coulomb and rotor-inertia term the model
   keeps outside its regressor (``regressor_excludes``), reduced to its base parameters (the columns
   that never act, or act only together, regrouped: :func:`~adaptarm.models.identifiable.regrouping`);
4. weighted least squares (each joint weighted by its own residual variance, from a first
   ordinary pass), with a Newey-West covariance (robust to what correlation the filter leaves in the
   decimated residuals) and Student-t intervals;
5. the control effectiveness per joint is the least-squares gain from the commanded to the delivered
   torque, ``tau_applied_i = lambda_i tau_i - k_i dq_i``, over the rows where no actuator stage clipped
   (``k_i dq_i``: a motor's back-EMF damping, fitted beside it; with the PWM chain lambda is Lambda times
   the torque-to-PWM map's gain, e.g. Quanser's 1.5 / 0.5 scales).

References: Gautier and Khalil, "Exciting trajectories for the identification of base inertial
parameters of robots", IJRR 11(4), 1992; Gautier, "Dynamic identification of robots with power model",
ICRA 1997 (parallel filtering and decimation).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text, dumps_strict
from .._validation import FloatArray
from ..errors import ParameterError
from ..logs.grid import SampleGrid, sample_grid
from ..models.base import KernelModel
from ..models.identifiable import BaseParameters, regrouping
from ..simulation.result import SimulationResult

# the terms a model may keep outside its regressor that identification adds as columns, by theta name
_EXTRA_TERMS = {"viscous": re.compile(r"^(bv\d+|joint\d+\.fv)$"), "coulomb": re.compile(r"^(bc\d+|joint\d+\.fc)$"),
                "rotor": re.compile(r"^(jr\d+|joint\d+\.Ia)$")}
_EXTRA_UNITS = {"viscous": "N m s/rad", "coulomb": "N m", "rotor": "kg m^2"}


@dataclass(frozen=True)
class IdentificationResult:
    """Estimates of the base parameters of a model from one log.

    Attributes
    ----------
    names : each base parameter as its combination of the model's (``I3L + I4L``, ``I2L + jr2``)
    estimate, std : least-squares estimate and its standard deviation
    ci_low, ci_high : the ``confidence`` interval (Student t)
    nominal : the model's own values of the same combinations
    units : of each base parameter
    condition_number : 2-norm condition number of the column-normalised regression matrix
        (invariant to units; above about 1e3 the log excites some combination poorly)
    residual_rms : per joint, the fit's RMS torque residual [N m]
    relative_residual : ``||b - A x|| / ||b||``
    effectiveness, effectiveness_ci : per joint (None when the log has no commanded torque)
    rows : equations used (samples x joints); ``settings``: how the fit was made; ``notes``: what
        a reader must know (columns not excited, terms not fitted, the torque used)
    """

    names: tuple[str, ...]
    estimate: FloatArray
    std: FloatArray
    ci_low: FloatArray
    ci_high: FloatArray
    nominal: FloatArray
    units: tuple[str, ...]
    confidence: float
    condition_number: float
    residual_rms: FloatArray
    relative_residual: float
    effectiveness: FloatArray | None
    effectiveness_ci: FloatArray | None
    rows: int
    model: str
    settings: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    base: BaseParameters | None = field(default=None, repr=False)

    def to_pandas(self) -> Any:
        """One row per base parameter: estimate, std, interval, nominal, unit."""
        import pandas as pd

        return pd.DataFrame({"parameter": self.names, "estimate": self.estimate, "std": self.std,
                             "ci_low": self.ci_low, "ci_high": self.ci_high, "nominal": self.nominal,
                             "unit": self.units})

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "model": self.model, "confidence": self.confidence, "condition_number": self.condition_number,
            "residual_rms": self.residual_rms.tolist(), "relative_residual": self.relative_residual, "rows": self.rows,
            "parameters": [{"name": n, "estimate": float(e), "std": float(s), "ci": [float(lo), float(hi)],
                            "nominal": float(nom), "unit": u}
                           for n, e, s, lo, hi, nom, u in zip(self.names, self.estimate, self.std, self.ci_low,
                                                              self.ci_high, self.nominal, self.units, strict=True)],
            "effectiveness": None if self.effectiveness is None else self.effectiveness.tolist(),
            "effectiveness_ci": None if self.effectiveness_ci is None else self.effectiveness_ci.tolist(),
            "settings": self.settings, "notes": list(self.notes),
        }
        return out

    def to_markdown(self) -> str:
        pct = f"{100 * self.confidence:g} %"
        lines = [f"# Identification: {self.model}", "",
                 f"{self.rows} equations; condition number {self.condition_number:.3g} (column-normalised); "
                 f"relative residual {self.relative_residual:.3g}; RMS torque residual per joint "
                 + ", ".join(f"{v:.3g}" for v in self.residual_rms) + " N m.", "",
                 f"| parameter | estimate | {pct} interval | std | nominal | unit |", "|---|---:|---:|---:|---:|---|"]
        for n, e, s, lo, hi, nom, u in zip(self.names, self.estimate, self.std, self.ci_low, self.ci_high,
                                           self.nominal, self.units, strict=True):
            lines.append(f"| `{n}` | {e:.5g} | [{lo:.5g}, {hi:.5g}] | {s:.2g} | {nom:.5g} | {u} |")
        if self.effectiveness is not None and self.effectiveness_ci is not None:
            lines += ["", f"| joint | effectiveness lambda | {pct} interval |", "|---|---:|---:|"]
            for j, (lam, ci) in enumerate(zip(self.effectiveness, self.effectiveness_ci, strict=True)):
                lines.append(f"| {j + 1} | {lam:.4g} | [{ci[0]:.4g}, {ci[1]:.4g}] |")
        lines += ["", "Settings: " + ", ".join(f"{k} = {v}" for k, v in self.settings.items()) + "."]
        if self.notes:
            lines += ["", *[f"- {note}" for note in self.notes]]
        return "\n".join(lines) + "\n"

    def save(self, directory: str | Path) -> Path:
        """Write ``identify.json``, ``identify.md`` and ``identify.csv`` (atomically)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        atomic_write_text(d / "identify.json", dumps_strict(self.to_dict(), indent=2) + "\n")
        atomic_write_text(d / "identify.md", self.to_markdown())
        atomic_write_text(d / "identify.csv", self.to_pandas().to_csv(index=False))
        return d


def extra_terms(model: KernelModel) -> list[tuple[str, str, int]]:
    """The (theta name, kind, joint index) of each friction and rotor term ``model`` keeps outside its
    regressor, in joint order per kind (QArm: ``bv2, bv3, bc2, bc3, jr2, jr3``)."""
    out: list[tuple[str, str, int]] = []
    for kind, pattern in _EXTRA_TERMS.items():
        names = [name for name in model.theta_names if pattern.match(name) and name in model.regressor_excludes]
        if len(names) == model.n_joints:
            out += [(name, kind, j) for j, name in enumerate(names)]
    return out


def _extra_columns(kind_joint: list[tuple[str, str, int]], n: int, dq: FloatArray, ddq: FloatArray,
                   width: float) -> FloatArray:
    """The extra columns for one sample: (n, k)."""
    out = np.zeros((n, len(kind_joint)))
    for c, (_, kind, j) in enumerate(kind_joint):
        if kind == "viscous":
            out[j, c] = dq[j]
        elif kind == "coulomb":
            out[j, c] = math.tanh(dq[j] / width) if width > 0 else float(np.sign(dq[j]))
        else:
            out[j, c] = ddq[j]
    return out


def _stack(model: KernelModel, terms: list[tuple[str, str, int]], q: FloatArray, dq: FloatArray, ddq: FloatArray,
           width: float) -> FloatArray:
    rows = [np.hstack((model.regressor(q[k], dq[k], ddq[k]), _extra_columns(terms, model.n_joints, dq[k], ddq[k], width)))
            for k in range(q.shape[0])]
    return np.vstack(rows)


def structural_base(model: KernelModel, terms: list[tuple[str, str, int]], width: float, *, seed: int = 0) -> BaseParameters:
    """The base parameters of the augmented regressor, from random states (which combinations any log
    could identify; a log identifies them if it excites them)."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    samples = max(200, 4 * (model.n_parameters + len(terms)) // n)
    q, dq, ddq = rng.uniform(-np.pi, np.pi, (samples, n)), rng.uniform(-2, 2, (samples, n)), rng.uniform(-2, 2, (samples, n))
    names = (*model.parameter_names, *(name for name, _, _ in terms))
    return regrouping(_stack(model, terms, q, dq, ddq, width), names)


def identify(log: SimulationResult, model: KernelModel, *, cutoff_hz: float = 10.0, order: int = 4,
             torque: str = "auto", confidence: float = 0.95, friction_width: float | None = None,
             decimation: int | None = None, hold: str = "auto", derivative_factor: float = 4.0,
             min_speed: float = 0.1, velocity: str = "logged",
             back_emf: Any = None) -> IdentificationResult:
    """Fit ``model``'s base parameters, friction, rotor inertia and effectiveness to ``log`` (module docstring).

    Parameters
    ----------
    log : the record (``adaptarm.logs.read_log``), on a grid of one period; gaps of whole periods
        (skipped cycles) are allowed and said in the notes and ``settings`` (``skipped_cycles``,
        ``gaps``, ``stretches``).
    model : gives the regressor and the nominal values (its friction and rotor terms outside the
        regressor are fitted as extra columns).
    cutoff_hz : of the zero-phase low-pass, below half the sample rate.
    order : of the Butterworth filter (applied forwards and backwards: twice this order, no lag).
    torque : ``"applied"`` (the delivered torque: a hardware log's ``Kt i``, a simulation's exact one),
        ``"commanded"`` (the controller's torque; then the fitted parameters are the true ones divided by
        the effectiveness, and no effectiveness is estimated) or ``"auto"`` (applied where the log has it).
    confidence : of the reported intervals, in (0, 1).
    friction_width : the Coulomb term's ``tanh`` width [rad/s]; default the model's, and ``sign`` if 0.
    decimation : keep every k-th filtered sample; default ``floor(rate / (2 cutoff))``.
    hold : when each logged torque acted, so that it is re-timed to its sample instant (without this the
        inertias come out about 1 % high at 500 Hz): ``"start"``, held from its stamp for one control
        period (a controller's command; a simulation's delivered torque), so it is read half a period
        earlier; ``"end"``, measured at the end of the period it acted in (a hardware log's ``Kt i``:
        the current is read before the cycle's new duty goes out), read half a period later;
        ``"none"``, a sample of a continuous signal (a continuous-time Simulink model's output);
        ``"auto"`` (default): ``"end"`` for a hardware log's delivered torque, else ``"start"``.  The
        control period is the run's (``rate_hz`` of its settings), which a trace recorded at one
        sample in ``k`` (``record_every``) spaces ``k`` periods apart.
    derivative_factor : the motion's filter (before the regressor) has ``derivative_factor x cutoff_hz``.
    min_speed : rows where a joint moves slower than this [rad/s] are left out: near a reversal the
        Coulomb column is only as good as the velocity's resolution (a Dynamixel's 0.024 rad/s unit)
        and the friction's smoothing width.  0 keeps every row.
    back_emf : per joint, the motor's electrical damping ``servos Kt Ke / R`` [N m s/rad] of a PWM-driven
        arm (:func:`electrical_damping`), or None.  The delivered torque ``Kt i`` then has a held part
        (the duty's) and a part ``-back_emf dq`` that follows the speed within a sample; only the held
        part is re-timed.  Without it the inertias of a PWM log come out low by ``back_emf h / 2``
        (1.2 % at the QArm's shoulder at 500 Hz).
    velocity : ``"logged"`` (default): the log's ``dq``, filtered, and ``ddq`` its gradient;
        ``"position"``: both from the filtered angle.  Sensor resolution enters the regressor (errors in
        the variables), which the intervals do not cover: a servo's 0.024 rad/s speed unit, or a
        4096-count angle differentiated twice, can bias the inertias by several of their standard
        deviations on a fast motion.

    Examples
    --------
    >>> from adaptarm.scenarios import get_scenario
    >>> sc = get_scenario("qarm-deficiency60")
    >>> s = sc.settings({"t_final": 30.0, "amplitude_deg": [40.0, 50.0], "omega": 1.3, "fidelity": "friction"})
    >>> fit = identify(sc.run(s, "ct"), sc.build(s, "ct").model)
    >>> fit.names[:2]
    ('m2 + 0.6886 m3', 'I2L + 0.01818 m3 + jr2')
    >>> bool(abs(fit.estimate[0] / fit.nominal[0] - 1) < 0.01), fit.effectiveness.round(3).tolist()
    (True, [0.4, 0.4])
    """
    from scipy import signal, stats

    if not (isinstance(confidence, float | int) and 0.0 < confidence < 1.0):
        raise ParameterError("confidence", f"must be in (0, 1), got {confidence!r}")
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 8:
        raise ParameterError("order", f"must be a whole number in 1..8, got {order!r}")
    for name, value in (("derivative_factor", derivative_factor), ("min_speed", min_speed)):
        if isinstance(value, bool) or not isinstance(value, float | int) or not math.isfinite(value) or value < 0:
            raise ParameterError(name, f"must be a finite number >= 0, got {value!r}")
    if derivative_factor < 1:
        raise ParameterError("derivative_factor", f"must be >= 1 (the motion's filter passes at least the parallel one), "
                                                  f"got {derivative_factor!r}")
    if velocity not in ("position", "logged"):
        raise ParameterError("velocity", f"must be 'position' or 'logged', got {velocity!r}")
    if hold not in ("auto", "start", "end", "none"):
        raise ParameterError("hold", f"must be 'auto', 'start', 'end' or 'none', got {hold!r}")
    if torque not in ("auto", "applied", "commanded"):
        raise ParameterError("torque", f"must be 'auto', 'applied' or 'commanded', got {torque!r}")
    n = model.n_joints
    if log.n_joints != n:
        raise ParameterError("model", f"has {n} joints, the log {log.n_joints}")
    t = np.asarray(log.t, float)
    if t.shape[0] < 10:
        raise ParameterError("LOG", f"has {t.shape[0]} samples; identification needs many more")
    # a paced run's skipped cycles leave gaps of whole periods: each stretch between them is filtered
    # and differenced on its own below, so that no filter or difference spans a gap
    grid = sample_grid(t, 0.05)
    h = grid.period
    rate = 1.0 / h
    if not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < 0.5 * rate):
        hint = " (the log's rate is below 10 Hz: is its t in seconds?)" if rate < 10 else ""
        raise ParameterError("cutoff_hz", f"must be in (0, {0.5 * rate:g}) Hz (half the log's rate), got {cutoff_hz!r}{hint}")
    notes: list[str] = []
    log, trimmed = _without_trailing_trip(log)
    if trimmed:
        notes.append(f"the last {trimmed} sample(s) (a supervisor trip: no command) are left out")
        t = np.asarray(log.t, float)
        grid = SampleGrid(grid.period, grid.cycles[: t.shape[0]])
    applied_ok = bool(np.all(np.isfinite(log.tau_applied)))
    source = ("applied" if applied_ok else "commanded") if torque == "auto" else torque
    if source == "applied" and not applied_ok:
        raise ParameterError("torque", "'applied': the log's delivered torque (current, tau_applied) is not finite at "
                                       "every sample")
    if torque == "auto" and source == "commanded":
        what = ("has no delivered torque" if not np.any(np.isfinite(log.tau_applied)) else
                "has a delivered torque that is not finite at every sample")
        notes.append(f"the log {what}: fitted to the commanded torque, so every parameter is the "
                     "true one divided by the joint's effectiveness, and no effectiveness is estimated")
    b_raw = log.tau_applied if source == "applied" else log.tau
    for name, arr in (("q", log.q), ("dq", log.dq), ("tau", log.tau)):
        if not np.all(np.isfinite(arr)):
            raise ParameterError("LOG", f"{name} has non-finite samples: identification needs every sample")
    edge = int(math.ceil(3.0 * rate / cutoff_hz))  # the filter's transients at both ends
    stretches = grid.segments()
    usable = [(a0, b0) for a0, b0 in stretches if b0 - a0 > 2 * edge + 10]
    if not usable and grid.gaps == 0:
        raise ParameterError("LOG", f"has {t.shape[0]} samples: too few for the filter's edges ({edge} samples at each "
                                    "end at this cutoff_hz; record longer, or raise cutoff_hz)")
    if not usable:
        longest = max(b0 - a0 for a0, b0 in stretches)
        raise ParameterError("LOG", f"has {grid.describe()}; no stretch between them is longer than the filter's edges "
                                    f"({edge} samples at each end at this cutoff_hz), the longest has {longest} samples: "
                                    "too few (a run that keeps its deadlines, or raise cutoff_hz)")
    if grid.gaps:
        left_out = len(stretches) - len(usable)
        notes.append(f"the log has {grid.describe()} (a paced run's missed deadlines; the arm held its last duty "
                     f"meanwhile): each of the {len(usable)} stretch(es) between the gaps is filtered and differenced "
                     f"on its own, so that no filter or difference spans a gap, and {edge} samples at each end of each "
                     "stretch are left out"
                     + (f"; {left_out} stretch(es) shorter than {2 * edge + 11} samples are left out whole" if left_out
                        else ""))
    period = _control_period(log, h)
    hardware = log.meta.get("mode") == "hardware"
    b_hold = hold if hold != "auto" else ("end" if source == "applied" and hardware else "start")
    c_hold = hold if hold != "auto" else "start"
    sos = signal.butter(order, cutoff_hz, fs=rate, output="sos")
    # the motion's filter passes more than the parallel filter, so that the regressor is evaluated on
    # the motion the parallel filter then sees (not on an already attenuated one)
    motion_hz = min(derivative_factor * cutoff_hz, 0.45 * rate)
    sos_motion = signal.butter(order, motion_hz, fs=rate, output="sos")
    step = int(decimation) if decimation is not None else max(1, int(rate / (2.0 * cutoff_hz)))
    if step < 1:
        raise ParameterError("decimation", f"must be >= 1, got {decimation!r}")
    clipped = np.zeros(t.shape[0], bool)
    for name in ("saturation", "rate_limit", "joint_limit"):
        flags = log.stage_flags.get(name)
        if flags is not None and flags.size:
            clipped |= np.any(flags > 0, axis=1)
    stops = log.stage_flags.get("joint_limit")
    on_stop = None
    if stops is not None and stops.size and np.any(stops > 0):  # a stop's force is in no column
        on_stop = np.convolve(np.any(stops > 0, axis=1).astype(float), np.ones(2 * edge + 1), mode="same") > 0
        notes.append("samples near a joint stop are left out (the stop's force is not in the model)")
    # per stretch: the filtered motion and the kept rows (indices into the stretch)
    motions = []
    for a0, b0 in usable:
        ts = t[a0:b0]
        q_f = signal.sosfiltfilt(sos_motion, log.q[a0:b0], axis=0)
        dq_f = (np.gradient(q_f, ts, axis=0) if velocity == "position"
                else signal.sosfiltfilt(sos_motion, log.dq[a0:b0], axis=0))
        ddq_f = np.gradient(dq_f, ts, axis=0)
        keep = np.arange(edge, b0 - a0 - edge, step)
        if min_speed > 0:  # near a reversal the Coulomb column is only as good as the velocity's resolution
            keep = keep[np.all(np.abs(dq_f[keep]) >= min_speed, axis=1)]
        if on_stop is not None:
            keep = keep[~on_stop[a0 + keep]]
        motions.append((a0, b0, q_f, dq_f, ddq_f, keep))
    kept = sum(m[-1].shape[0] for m in motions)
    filled = (log.meta.get("import") or {}).get("filled", {})
    if source == "applied" and ("saturation" in filled or "rate_limit" in filled):
        notes.append("the file has no clipping flags: samples where the actuator saturated cannot be left out of "
                     "the effectiveness, which then comes out low if it did")
    if kept * n < 3 * (model.n_parameters + 3 * n):
        raise ParameterError("LOG", f"leaves {kept} samples after the filter's edges, decimation and the minimum "
                                    f"speed{' and the gaps' if grid.gaps else ''}: too few for "
                                    f"{model.n_parameters + 3 * n} parameters (record longer and faster motion, or "
                                    "lower min_speed, --min-speed)")
    width = float(model.theta_dict().get("friction_width", 0.0)) if friction_width is None else float(friction_width)
    terms = extra_terms(model)
    base = structural_base(model, terms, width)
    names_full = (*model.parameter_names, *(name for name, _, _ in terms))
    c_emf = None
    if back_emf is not None and source == "applied":
        c_emf = np.broadcast_to(np.asarray(back_emf, dtype=float), (n,))
        if not np.all(np.isfinite(c_emf)) or np.any(c_emf < 0):
            raise ParameterError("back_emf", f"must be finite and >= 0 per joint [N m s/rad], got {c_emf.tolist()}")
    rows_a, rows_b, rows_c, rows_dq, rows_clipped = [], [], [], [], []
    for a0, b0, q_f, dq_f, ddq_f, keep in motions:
        ts = t[a0:b0]
        # parallel filtering: the regressor's columns (from the filtered motion) and the torque pass through
        # the same filter, so tau_f = A_f x holds for the filtered signals even for the nonlinear columns
        full = base.reduce(_stack(model, terms, q_f, dq_f, ddq_f, width).reshape(b0 - a0, n, -1))
        rows_a.append(signal.sosfiltfilt(sos, full, axis=0)[keep])
        if c_emf is not None:
            held_part = b_raw[a0:b0] + c_emf * log.dq[a0:b0]  # the duty's torque, held over the period
            b_timed = _retimed(ts, held_part, b_hold, period) - c_emf * log.dq[a0:b0]
        else:
            b_timed = _retimed(ts, b_raw[a0:b0], b_hold, period)
        rows_b.append(signal.sosfiltfilt(sos, b_timed, axis=0)[keep])
        rows_c.append(signal.sosfiltfilt(sos, _retimed(ts, log.tau[a0:b0], c_hold, period), axis=0)[keep])
        rows_dq.append(dq_f[keep])
        rows_clipped.append(clipped[a0 + keep])
    a = np.concatenate(rows_a).reshape(kept * n, -1)
    b_k, c_k, dq_k, clipped_k = (np.concatenate(rows) for rows in (rows_b, rows_c, rows_dq, rows_clipped))
    b = b_k.reshape(-1)
    joint = np.tile(np.arange(n), kept)
    scale = np.linalg.norm(a, axis=0)
    if np.any(scale == 0):
        raise ParameterError("LOG", "does not excite " + ", ".join(base.describe()[i] for i in np.flatnonzero(scale == 0))
                                    + " at all")
    sv = np.linalg.svd(a / scale, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if not math.isfinite(cond) or cond > 1e8:
        raise ParameterError("LOG", f"does not excite every base parameter (condition number {cond:.3g}): use a richer "
                                    "trajectory (several frequencies, larger amplitudes)")
    if cond > 1e3:
        notes.append(f"condition number {cond:.3g}: the log excites some combination poorly; wide intervals follow")
    x, *_ = np.linalg.lstsq(a, b, rcond=None)  # ordinary pass: each joint's residual variance
    res = b - a @ x
    sigma = np.array([np.sqrt(np.mean(res[joint == j] ** 2)) for j in range(n)])
    floor = 1e-12 * float(np.max(sigma)) if np.max(sigma) > 0 else 1.0
    sigma = np.maximum(sigma, floor)  # an exact joint: a large but finite weight
    w = 1.0 / sigma[joint]
    aw, bw = a * w[:, None], b * w
    x, *_ = np.linalg.lstsq(aw, bw, rcond=None)
    rw = bw - aw @ x
    dof = max(1, aw.shape[0] - aw.shape[1])
    cov = _newey_west(aw, rw, n, dof)
    std = np.sqrt(np.diag(cov))
    tq = float(stats.t.ppf(0.5 + 0.5 * confidence, dof))
    res = b - a @ x
    residual_rms = np.array([np.sqrt(np.mean(res[joint == j] ** 2)) for j in range(n)])
    nominal_full = np.concatenate((model.parameters, [model.theta_dict()[name] for name, _, _ in terms]))
    units_full = (*(model.parameter_units or ("",) * model.n_parameters), *(_EXTRA_UNITS[kind] for _, kind, _ in terms))
    names = tuple(base.describe())
    units = tuple(units_full[c] for c in base.columns)
    lam = lam_ci = None
    if source == "applied":
        lam, lam_ci = _effectiveness(c_k, b_k, dq_k, clipped_k, confidence)
        if lam is None:
            notes.append("no commanded torque without a clipping stage in the kept rows: effectiveness not estimated")
    relative = float(np.linalg.norm(res) / max(np.linalg.norm(b), np.finfo(float).tiny))
    if relative > 0.2:
        notes.append(f"the model explains the torque poorly (relative residual {relative:.2g}): check the units (angles "
                     "in rad, time in s, torque in N m), the model (--model) and the column map")
    for i, col in enumerate(base.columns):
        name = names_full[col]
        if name in {nm for nm, _, _ in terms} and x[i] + 3 * std[i] < 0:
            notes.append(f"{name} = {x[i]:.3g} is negative beyond 3 standard deviations: a friction or rotor term "
                         "cannot be; the log or the model is off")
    if lam is not None and np.any(~np.isfinite(lam)):
        notes.append("no effectiveness for joint(s) " + ", ".join(str(j + 1) for j in np.flatnonzero(~np.isfinite(lam)))
                     + ": their commanded torque (and speed) never varies in the kept rows")
    if log.meta.get("truncated"):
        notes.append("the log was cut short (its last chunk is incomplete): the samples after it are missing")
    fitted_kinds = sorted({kind for _, kind, _ in terms})
    outside = [name for name in model.regressor_excludes
               if name not in {nm for nm, _, _ in terms} and model.theta_dict().get(name, 0.0) != 0.0]
    if outside:
        notes.append("terms of the model outside this fit (held at their values, so absorbed by the residual or "
                     "the other parameters): " + ", ".join(f"{k} = {model.theta_dict()[k]:g}" for k in outside))
    settings = {"cutoff_hz": float(cutoff_hz), "order": order, "torque": source, "hold": b_hold,
                "back_emf": None if back_emf is None else np.broadcast_to(np.asarray(back_emf, float), (n,)).tolist(),
                "control_period": period, "velocity": velocity,
                "derivative_factor": float(derivative_factor), "min_speed": float(min_speed), "decimation": step,
                "edge_samples": edge, "rate_hz": rate, "friction_width": width, "extra_terms": fitted_kinds,
                "skipped_cycles": grid.skipped, "gaps": grid.gaps, "stretches": len(usable)}
    return IdentificationResult(
        names=names, estimate=x, std=std, ci_low=x - tq * std, ci_high=x + tq * std, nominal=base.beta(nominal_full),
        units=units, confidence=float(confidence), condition_number=cond, residual_rms=residual_rms,
        relative_residual=float(np.linalg.norm(res) / max(np.linalg.norm(b), np.finfo(float).tiny)),
        effectiveness=lam, effectiveness_ci=lam_ci, rows=int(a.shape[0]), model=model.name, settings=settings,
        notes=tuple(notes), base=base,
    )


def newey_west_lags(samples: int) -> int:
    """Bartlett-kernel lags of the Newey-West covariance for ``samples`` rows: ``ceil(4 (m / 100)^(2/9))``
    (Newey and West, Review of Economic Studies 61(4), 1994)."""
    return int(math.ceil(4.0 * (samples / 100.0) ** (2.0 / 9.0)))


def _newey_west(a: FloatArray, r: FloatArray, n: int, dof: int) -> FloatArray:
    """Covariance of the least-squares estimate robust to residuals correlated over neighbouring samples
    and unequal across them (the sandwich ``B^-1 S B^-1``, ``S`` with Bartlett weights): the filter
    correlates what decimation leaves of the noise, and sensor errors enter the regressor too."""
    m = a.shape[0] // n
    scores = (a * r[:, None]).reshape(m, n, -1).sum(axis=1)  # one score per sample (its joints together)
    s = scores.T @ scores
    lags = newey_west_lags(m)
    for lag in range(1, lags + 1):
        g = scores[lag:].T @ scores[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (g + g.T)
    bread = np.linalg.inv(a.T @ a)
    return bread @ s @ bread * (a.shape[0] / dof)


def electrical_damping(actuation: Any) -> FloatArray | None:
    """``servos Kt Ke / R`` per joint of a PWM actuator chain (its motor's back-EMF damping), else None."""
    from ..actuators.chain import PWMActuation

    if not isinstance(actuation, PWMActuation):
        return None
    m = actuation.motor
    return np.asarray(m.servos, float) * m.hot_kt * m.effective_ke / m.hot_resistance


def _control_period(log: SimulationResult, grid: float) -> float:
    """The run's control period: ``1 / rate_hz`` of its settings where they say, else the log's grid."""
    for settings in ((log.meta.get("config") or {}).get("settings"), log.meta.get("settings")):
        if isinstance(settings, dict) and isinstance(settings.get("rate_hz"), int | float) and settings["rate_hz"] > 0:
            return 1.0 / float(settings["rate_hz"])
    return grid


def _retimed(t: FloatArray, tau: FloatArray, hold: str, period: float) -> FloatArray:
    """The held torque's value at the sample instants: a torque held over ``[t_k, t_k + period)``
    (``"start"``) is centred half a period after its stamp, so the signal at ``t`` is the log's at
    ``t - period / 2``; one that acted over ``[t_k - period, t_k)`` (``"end"``) is read at ``t + period / 2``
    (linear interpolation between samples, the end values beyond them)."""
    if hold == "none":
        return tau
    shift = -0.5 * period if hold == "start" else 0.5 * period
    return np.column_stack([np.interp(t + shift, t, tau[:, j]) for j in range(tau.shape[1])])


def _without_trailing_trip(log: SimulationResult) -> tuple[SimulationResult, int]:
    """The log without its last samples where the command is not finite (a hardware run's trip row)."""
    import copy

    ok = np.all(np.isfinite(log.tau), axis=1)
    if ok.all() or not ok.any():
        return log, 0
    last = int(np.flatnonzero(ok)[-1])
    if ok[: last + 1].all() and last < ok.shape[0] - 1:
        cut = copy.copy(log)
        for name in ("t", "q", "dq", "qd", "dqd", "e", "r", "tau", "tau_applied", "delta"):
            setattr(cut, name, getattr(log, name)[: last + 1])
        cut.stage_flags = {k: v[: last + 1] for k, v in log.stage_flags.items()}
        return cut, ok.shape[0] - 1 - last
    return log, 0


def _effectiveness(commanded: FloatArray, applied: FloatArray, dq: FloatArray, clipped: FloatArray,
                   confidence: float) -> tuple[FloatArray | None, FloatArray | None]:
    """Per joint, the least-squares gain in ``applied = lambda commanded - k dq`` and its interval
    (``k dq``: the motor's back-EMF damping, fitted beside it so that it does not bias lambda; the
    interval from the same Newey-West covariance as the parameters')."""
    from scipy import stats

    rows = ~clipped
    if rows.sum() < 4:
        return None, None
    u, y, v = commanded[rows], applied[rows], dq[rows]
    n = u.shape[1]
    lam, ci = np.full(n, np.nan), np.full((n, 2), np.nan)
    for j in range(n):
        a = np.column_stack((u[:, j], -v[:, j]))
        if np.linalg.matrix_rank(a) < 2:
            continue
        coef, *_ = np.linalg.lstsq(a, y[:, j], rcond=None)
        r = y[:, j] - a @ coef
        dof = max(1, a.shape[0] - 2)
        se = math.sqrt(_newey_west(a, r, 1, dof)[0, 0])
        tq = float(stats.t.ppf(0.5 + 0.5 * confidence, dof))
        lam[j], ci[j] = coef[0], (coef[0] - tq * se, coef[0] + tq * se)
    return lam, ci
