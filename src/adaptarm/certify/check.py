"""A run checked against a certificate (``adaptarm verify --certificate FILE``).

Two steps:

1. :func:`check_matches`: the certificate is for this scenario, this law and these gains (every
   setting but those of :data:`~adaptarm.certify.certificate.RUN_ONLY_SETTINGS`); a mismatch is a
   :class:`~adaptarm.errors.ParameterError` naming ``--certificate`` and the first settings that differ.
2. :func:`check_run`: the run's states stay inside the region (if not: the first time and coordinate
   it leaves by; the certificate does not apply from then on), and the premises hold along it while it
   is inside: ``||X|| / ||z||`` below rho and below the certified bound, the effectiveness and its
   estimate where the premise needs them, ``lmin(M(q))`` above the certified lower bound, and the
   certificate's own verdict.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..analysis.lyapunov import auxiliary_term
from ..errors import ParameterError
from ..verification.checks import Check
from .certificate import Certificate, closed_loop_settings
from .region import KEYS


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_matches(cert: Certificate, scenario: str, controller: str, settings: Mapping[str, Any], gains: Mapping[str, Any],
                  name: str = "--certificate") -> None:
    """Refuse a certificate made for another scenario, law or closed loop (module docstring)."""
    if cert.scenario != scenario:
        raise ParameterError(name, f"is for scenario {cert.scenario!r}, not {scenario!r}")
    if cert.controller != controller:
        raise ParameterError(name, f"is for controller {cert.controller!r}, not {controller!r}")
    want, have = closed_loop_settings(cert.settings), closed_loop_settings(settings)
    differ = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
    want_gains, have_gains = closed_loop_settings(cert.gains), closed_loop_settings(gains)
    differ += sorted(k for k in set(want_gains) | set(have_gains) if want_gains.get(k) != have_gains.get(k) and k not in differ)
    if differ:
        shown = "; ".join(f"{k}: certificate {_short(want.get(k, cert.gains.get(k)))}, this run "
                          f"{_short(have.get(k, gains.get(k)))}" for k in differ[:3])
        raise ParameterError(name, f"was made for other settings ({len(differ)} differ: {shown}); certify these settings "
                                   "or run with the certificate's")


def run_states(result: Any, trajectory: Any) -> dict[str, FloatArray]:
    """The region's coordinates along a run: one (samples, joints) array per key of the region."""
    ddqd = trajectory.evaluate_many(np.asarray(result.t))[2]
    return {"qd": np.asarray(result.qd), "dqd": np.asarray(result.dqd), "ddqd": np.asarray(ddqd), "e": np.asarray(result.e),
            "r": np.asarray(result.r), "delta_hat": np.asarray(result.delta_hat), "delta": np.asarray(result.delta)}


def first_exit(cert: Certificate, t: FloatArray, states: Mapping[str, FloatArray]) -> tuple[int | None, str]:
    """The first sample outside the region (None if none) and what left: ``"e[0] = 0.5 outside [-0.05, 0.05]"``."""
    first, what = None, ""
    for key in KEYS:
        box = getattr(cert.region, key)
        if box is None or key not in states or states[key].size == 0:
            continue
        lo = np.array([iv[0] for iv in box])
        hi = np.array([iv[1] for iv in box])
        outside = (states[key] < lo) | (states[key] > hi)
        rows = np.flatnonzero(outside.any(axis=1))
        if rows.size and (first is None or rows[0] < first):
            k = int(rows[0])
            j = int(np.flatnonzero(outside[k])[0])
            first = k
            what = f"{key}[{j}] = {states[key][k, j]:.6g} outside [{lo[j]:.6g}, {hi[j]:.6g}] at t = {t[k]:.6g} s"
    return first, what


def check_run(cert: Certificate, result: Any, setup: Any) -> list[Check]:
    """The certificate's checks along one run (module docstring); each a :class:`~adaptarm.verification.checks.Check`."""
    t = np.asarray(result.t)
    states = run_states(result, setup.trajectory)
    k_exit, what = first_exit(cert, t, states)
    inside = len(t) if k_exit is None else k_exit
    checks = [Check(
        "certificate_region", k_exit is None, float(t[-1] if k_exit is None else t[k_exit]), float(t[-1]),
        f"the run stays inside the certificate's region for all {t[-1]:g} s" if k_exit is None else
        f"the run leaves the region: {what}; the certificate does not apply from then on "
        f"({100.0 * inside / len(t):.3g} % of the samples before it)")]
    checks.append(Check("certificate_verdict", cert.certified, float(len(cert.open_premises)), 0.0,
                        "every required premise certified" if cert.certified else
                        "premises not proved: " + ", ".join(f"{p.name} ({p.status})" for p in cert.open_premises)))
    model, ctrl = setup.model, setup.controller
    mu = np.asarray(ctrl.mu, dtype=float)
    worst_excess, worst_ratio, worst_at = -np.inf, 0.0, 0.0
    bound = cert.ratio_bound.get("upper")
    stride = max(1, inside // 4000)  # at most about 4000 points: a check, not a second simulation
    for k in range(0, inside, stride):
        e, r = states["e"][k], states["r"][k]
        z = float(np.sqrt(e @ e + r @ r))
        if z == 0.0:
            continue
        qd, dqd, ddqd = states["qd"][k], states["dqd"][k], states["ddqd"][k]
        de = r - mu * e
        ratio = float(np.linalg.norm(auxiliary_term(model, qd - e, dqd - de, qd, dqd, ddqd, mu))) / z
        excess = ratio - float(ctrl.rho(e))
        if excess > worst_excess:
            worst_excess, worst_ratio, worst_at = excess, ratio, float(t[k])
    if inside == 0 or worst_excess == -np.inf:
        checks.append(Check("certificate_ratio_3_29", True, 0.0, 0.0, "nothing to check: no sample inside the region with "
                                                                      "z != 0 (see certificate_region)"))
    else:
        above_bound = bound is not None and worst_ratio > float(bound) * (1.0 + 1e-9)
        checks.append(Check(
            "certificate_ratio_3_29", worst_excess <= 0.0 and not above_bound, worst_ratio, float(ctrl.rho0),
            f"largest ||X||/||z|| - rho along the run inside the region: {worst_excess:.4g} (ratio {worst_ratio:.4g} at t = "
            f"{worst_at:g} s)" + (f"; ABOVE the certified bound {bound:.6g}: the certificate is wrong" if above_bound else
                                  (f"; certified bound {bound:.6g}" if bound is not None else ""))))
    eff = cert.premise("effectiveness")
    bounds = cert.region.estimator_bounds
    if bounds is not None and inside:
        dh = states["delta_hat"][:inside]
        low = float(np.min(dh - np.asarray(bounds[0])))
        high = float(np.min(np.asarray(bounds[1]) - dh))
        checks.append(Check("certificate_effectiveness", eff.holds and min(low, high) >= 0.0, min(low, high), 0.0,
                            f"delta_hat inside [delta_min, delta_max] by {min(low, high):.4g} while inside the region; "
                            f"premise: {eff.status} ({eff.detail})"))
    else:
        checks.append(Check("certificate_effectiveness", eff.holds, 0.0 if eff.margin is None else float(eff.margin), 0.0,
                            f"premise: {eff.status} ({eff.detail})"))
    lower = cert.inertia.get("lower")
    if inside:
        q = np.asarray(result.q)[:inside:stride]
        lmin = min(float(np.linalg.eigvalsh(model.inertia(qk))[0]) for qk in q)
        ok = lmin > 0.0 and (lower is None or lmin >= float(lower))
        checks.append(Check("certificate_lyapunov_pd", ok, lmin, 0.0 if lower is None else float(lower),
                            f"smallest lmin(M(q)) along the run inside the region {lmin:.6g}"
                            + (f", certified lower bound {float(lower):.6g}" if lower is not None else " (bound sampled)")))
    return checks
