"""What explains the thesis's chapter 5: a fit of the few unknown hardware parameters of the simulated
QArm to the 60 numbers of Tables 5.1-5.5.

The simulated chapter 5 errors are 20 to 1,300 times smaller than the thesis's hardware errors.  This
module searches the hardware effects that nobody measured for the values under which the simulation
gives the thesis's tables:

=====================  ==============  ===============================================================
parameter              range           effect (setting of the ``qarm-<case>`` scenarios)
=====================  ==============  ===============================================================
``m_L``                0 .. 0.6 kg     end-effector / gripper mass outside the controller's regressor
``coulomb_scale``      1 .. 3          Coulomb friction over its identified value (``plant_error``)
``cutoff_hz``          5 .. 200 Hz     low-pass of the velocity differenced from the encoder angle
``pwm_scale_shoulder`` 0.5 .. 1.5      torque-to-PWM gain error of the shoulder (Quanser's model: 1.5)
``pwm_scale_elbow``    0.5 .. 1.5      and of the elbow (Quanser's model: 0.5)
=====================  ==============  ===============================================================

on top of the ``limits`` fidelity (4096-count encoder, joint stops) with the velocity differenced from
the angle.
The objective is the RMS over the table entries of ``log10(simulated / thesis)`` (entries span six
decades; a factor of 10 counts 1); a run that diverges counts 3 (a factor of 1000) for each of its
entries.  The search is scipy's differential evolution; each generation's population is one sweep
(:mod:`adaptarm.sweeps`, ``[[points]]``), so it runs on all cores, resumes, and could run on Dask.
One case is held out of the fit and predicted.  The result (``qarm_hardware_fit.json`` beside this
package's scenarios) defines the ``hardware`` fidelity level.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_write_text, dumps_strict
from ..errors import ParameterError
from ..scenarios.qarm_ch5 import CAMPAIGN_DEFAULTS, CASES

CONTROLLERS = ("sac", "bac", "pac")
ROW_NAMES = ("int e1^2", "int e2^2", "int tau1^2", "int tau2^2")
HELD_OUT = "deficiency40"
DIVERGED_PENALTY = 3.0  # decades counted for each entry of a diverged run


@dataclass(frozen=True)
class FitParameter:
    name: str
    low: float
    high: float
    log: bool
    doc: str


PARAMETERS = (
    FitParameter("m_L", 0.0, 0.6, False, "end-effector load outside the regressor [kg]"),
    FitParameter("coulomb_scale", 1.0, 3.0, False, "Coulomb friction over its identified value"),
    FitParameter("cutoff_hz", 5.0, 200.0, True, "low-pass of the differenced velocity [Hz]"),
    FitParameter("pwm_scale_shoulder", 0.5, 1.5, False, "torque-to-PWM gain of the shoulder"),
    FitParameter("pwm_scale_elbow", 0.5, 1.5, False, "torque-to-PWM gain of the elbow"),
)
# each effect off, for the ablation: the value under which it does not act
OFF = {"m_L": 0.0, "coulomb_scale": 1.0, "cutoff_hz": None, "pwm_scale_shoulder": 1.0, "pwm_scale_elbow": 1.0}


def hardware_settings(values: dict[str, float | None]) -> dict[str, Any]:
    """The scenario settings of a set of fitted values (``cutoff_hz`` None: the speed channel instead)."""
    out: dict[str, Any] = {"fidelity": "limits"}
    if values.get("cutoff_hz") is None:
        out["velocity"] = "speed"
    else:
        out.update(velocity="difference", velocity_cutoff_hz=float(values["cutoff_hz"]))  # type: ignore[arg-type]
    out["m_L"] = float(values.get("m_L", 0.0) or 0.0)
    scale = float(values.get("coulomb_scale", 1.0) or 1.0)
    if scale != 1.0:
        out["plant_error"] = {"bc2": scale - 1.0, "bc3": scale - 1.0}
    out["pwm_scale"] = [float(values.get("pwm_scale_shoulder", 1.0) or 1.0), float(values.get("pwm_scale_elbow", 1.0) or 1.0)]
    return out


def _case_settings(case: str) -> dict[str, Any]:
    """The settings that make ``qarm-deficiency60`` run ``case`` (every case with the same keys)."""
    full = {**CAMPAIGN_DEFAULTS, **CASES[case]}
    keys = ("delta", "delta_min", "delta_max", "delta_hat0", "gamma_phi_bac", "gamma_delta")
    out = {k: full[k] for k in keys}
    out["gamma_phi_pac"] = full.get("gamma_phi_pac", full["gamma_phi"])
    return out


def _from_unit(x: np.ndarray) -> dict[str, float]:
    return {p.name: float(v) for p, v in zip(PARAMETERS, x, strict=True)}


def _bounds() -> list[tuple[float, float]]:
    return [(math.log10(p.low), math.log10(p.high)) if p.log else (p.low, p.high) for p in PARAMETERS]


def _decode(x: np.ndarray) -> dict[str, float]:
    return {p.name: float(10.0 ** v if p.log else v) for p, v in zip(PARAMETERS, x, strict=True)}


def thesis_vector(cases: tuple[str, ...]) -> np.ndarray:
    from .ch5 import THESIS_TABLES

    return np.array([THESIS_TABLES[case][c][r] for case in cases for c in CONTROLLERS for r in range(4)])


def log_errors(sim: np.ndarray, thesis: np.ndarray) -> np.ndarray:
    """``log10(sim / thesis)`` per entry; a diverged run's entries (NaN) count :data:`DIVERGED_PENALTY`."""
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.log10(sim / thesis)
    return np.where(np.isfinite(err), err, DIVERGED_PENALTY)


def objective(sim: np.ndarray, thesis: np.ndarray) -> float:
    return float(np.sqrt(np.mean(log_errors(sim, thesis) ** 2)))


def evaluate(candidates: list[dict[str, float | None]], cases: tuple[str, ...], folder: Path, *,
             workers: int | None = None, t_final: float | None = None) -> np.ndarray:
    """The table entries (cases x controllers x 4 rows; NaN for a diverged run) of each candidate, from
    one sweep over candidates x cases x controllers in ``folder`` (reused where it already ran)."""
    from ..sweeps import parse_spec, run_sweep
    from ..sweeps.execute import load_runs
    from ..sweeps.spec import spec_hash

    points = []
    for values in candidates:
        hw = hardware_settings(values)
        for case in cases:
            points.append({**_case_settings(case), **{k: v for k, v in hw.items() if k not in ("fidelity",)},
                           "plant_error": hw.get("plant_error"), "velocity_cutoff_hz": hw.get("velocity_cutoff_hz")})
    settings: dict[str, Any] = {"fidelity": "limits", "record_every": 50}
    if t_final is not None:
        settings["t_final"] = float(t_final)
    spec = parse_spec({"scenario": "qarm-deficiency60", "controllers": list(CONTROLLERS), "settings": settings,
                       "points": points, "chunk_size": 3, "seed": 0})
    out = folder / f"sweep-{spec_hash(spec)}"
    run_sweep(spec, out, workers=workers)
    df = load_runs(out).sort_values("run")
    values = np.column_stack([df[f"{m}{j}"].to_numpy(float) for m, j in (("ise", 1), ("ise", 2), ("ist", 1), ("ist", 2))])
    values[df["diverged"].to_numpy(bool) | (df["error"].astype(str) != "").to_numpy()] = np.nan
    return values.reshape(len(candidates), len(cases) * len(CONTROLLERS) * 4)


def fit_hardware(out: str | Path, *, seed: int = 2023, popsize: int = 5, generations: int = 8,
                 workers: int | None = None, held_out: str = HELD_OUT, t_final: float | None = None,
                 console: Any = None) -> dict[str, Any]:
    """Fit :data:`PARAMETERS` to Tables 5.1-5.5 without ``held_out``; returns (and writes to
    ``out/fit.json``) the best values, objective, per-entry errors, the held-out prediction, the
    ablation of each effect and the starting point (the ``motor`` fidelity's objective)."""
    from scipy.optimize import differential_evolution

    if held_out not in CASES:
        raise ParameterError("held_out", f"must be one of {', '.join(CASES)}, got {held_out!r}")
    for name, value, low in (("popsize", popsize, 2), ("generations", generations, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ParameterError(name, f"must be a whole number >= {low}, got {value!r}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    fit_cases = tuple(c for c in CASES if c != held_out)
    thesis_fit = thesis_vector(fit_cases)
    history: list[dict[str, Any]] = []
    started = time.perf_counter()

    def population(func: Any, xs: Any) -> list[float]:  # scipy's map-like: a whole generation at once
        xs = [np.asarray(x, float) for x in xs]
        sims = evaluate([_decode(x) for x in xs], fit_cases, folder / "sweeps", workers=workers, t_final=t_final)
        values = [objective(s, thesis_fit) for s in sims]
        history.append({"generation": len(history), "best": min(values), "median": float(np.median(values)),
                        "wall_s": time.perf_counter() - started})
        if console is not None:
            console.print(f"generation {len(history) - 1}: best {min(values):.4f}, median {np.median(values):.4f} "
                          f"({time.perf_counter() - started:.0f} s)", markup=False)
        return values

    result = differential_evolution(lambda x: 0.0, _bounds(), workers=population, updating="deferred", popsize=popsize,
                                    maxiter=generations, seed=seed, polish=False, init="latinhypercube", tol=0.0)
    best = _decode(result.x)
    all_cases = tuple(CASES)
    thesis_all = thesis_vector(all_cases)
    variants: list[tuple[str, dict[str, float | None]]] = [("fitted", dict(best))]
    variants += [(f"without {name}", {**best, name: OFF[name]}) for name in OFF]
    sims = evaluate([v for _, v in variants], all_cases, folder / "sweeps", workers=workers, t_final=t_final)
    by_name = dict(zip([n for n, _ in variants], sims, strict=True))
    by_name["motor (before)"] = _motor_entries(all_cases, t_final)
    n_case = len(CONTROLLERS) * 4
    index = {case: slice(i * n_case, (i + 1) * n_case) for i, case in enumerate(all_cases)}
    fit_idx = np.concatenate([np.arange(index[c].start, index[c].stop) for c in fit_cases])
    held_idx = np.arange(index[held_out].start, index[held_out].stop)

    def scores(entries: np.ndarray) -> dict[str, float]:
        return {"fit_cases": objective(entries[fit_idx], thesis_all[fit_idx]),
                "held_out": objective(entries[held_idx], thesis_all[held_idx]),
                "all": objective(entries, thesis_all)}

    report = {
        "parameters": [{"name": p.name, "low": p.low, "high": p.high, "log": p.log, "doc": p.doc} for p in PARAMETERS],
        "best": best, "settings": hardware_settings(best), "held_out": held_out, "fit_cases": list(fit_cases),
        "objective": "RMS over the table entries of log10(simulated / thesis); a diverged run counts "
                     f"{DIVERGED_PENALTY} per entry",
        "scores": {name: scores(entries) for name, entries in by_name.items()},
        "entries": {name: entries.tolist() for name, entries in by_name.items()},
        "thesis": thesis_all.tolist(), "cases": list(all_cases), "controllers": list(CONTROLLERS),
        "rows": list(ROW_NAMES),
        "search": {"method": "scipy.optimize.differential_evolution", "seed": seed, "popsize": popsize,
                   "generations": generations, "evaluations": int(result.nfev), "history": history,
                   "t_final": t_final if t_final is not None else CAMPAIGN_DEFAULTS["t_final"],
                   "wall_s": time.perf_counter() - started,
                   "command": f"adaptarm fit-ch5 --seed {seed} --popsize {popsize} --generations {generations}"
                              + (f" --held-out {held_out}" if held_out != HELD_OUT else "")},
    }
    atomic_write_text(folder / "fit.json", dumps_strict(report, indent=2) + "\n")
    return report


def _motor_entries(cases: tuple[str, ...], t_final: float | None) -> np.ndarray:
    """The table entries of the default ``motor`` fidelity (the gap before any hardware effect)."""
    from ..errors import SimulationDiverged
    from ..scenarios import get_scenario

    out = []
    for case in cases:
        sc = get_scenario(f"qarm-{case}")
        for c in CONTROLLERS:
            settings = {"record_every": 50, **({"t_final": t_final} if t_final is not None else {})}
            try:
                m = sc.run(sc.settings(settings), c).metrics
                out += [m.ise[0], m.ise[1], m.ist[0], m.ist[1]]
            except SimulationDiverged:
                out += [np.nan] * 4
    return np.array(out)


# -- the report section --------------------------------------------------------------------------

CLAIMS = (
    ("PAC tracks best (smallest int e1^2 + int e2^2) in every deficiency case",
     lambda t: all(_ise(t, case, "pac") < min(_ise(t, case, "sac"), _ise(t, case, "bac"))
                   for case in CASES if case.startswith("deficiency"))),
    ("SAC's error grows with the deficiency (20 -> 40 -> 60 -> 80 %)",
     lambda t: all(_ise(t, a, "sac") < _ise(t, b, "sac") for a, b in
                   (("deficiency20", "deficiency40"), ("deficiency40", "deficiency60"), ("deficiency60", "deficiency80")))),
    ("BAC tracks better than SAC at 40 % deficiency and beyond",
     lambda t: all(_ise(t, case, "bac") < _ise(t, case, "sac") for case in ("deficiency40", "deficiency60", "deficiency80"))),
    ("PAC commands the most torque (int tau1^2 + int tau2^2) in every deficiency case",
     lambda t: all(_ist(t, case, "pac") > max(_ist(t, case, "sac"), _ist(t, case, "bac"))
                   for case in CASES if case.startswith("deficiency"))),
)


def _ise(table: dict[str, dict[str, list[float]]], case: str, c: str) -> float:
    return table[case][c][0] + table[case][c][1]


def _ist(table: dict[str, dict[str, list[float]]], case: str, c: str) -> float:
    return table[case][c][2] + table[case][c][3]


def _claim(check: Any, table: dict[str, dict[str, list[float]]]) -> bool | None:
    try:
        return bool(check(table))
    except (KeyError, TypeError):
        return None


def hardware_tables(outcomes: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    """Tables 5.1-5.5 of the ``hw-<case>-<controller>`` runs (NaN for a diverged run)."""
    out: dict[str, dict[str, list[float]]] = {}
    for case in CASES:
        out[case] = {}
        for c in CONTROLLERS:
            res = outcomes[f"hw-{case}-{c}"].result
            out[case][c] = [float("nan")] * 4 if res is None else [*res.metrics.ise, *res.metrics.ist]
    return out


def run_hardware_cases(out: Path, resume: bool, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The 15 case x controller runs at the ``hardware`` fidelity (run store, resumable)."""
    from .ch5 import TRACE_EVERY
    from .store import run_or_load

    base = {**(overrides or {}), "fidelity": "hardware", "record_every": TRACE_EVERY}
    return {f"hw-{case}-{c}": run_or_load(Path(out) / "ch5", f"hw-{case}-{c}", f"qarm-{case}", c, base, resume)
            for case in CASES for c in CONTROLLERS}


def hardware_markdown(fit: dict[str, Any], outcomes: dict[str, Any]) -> str:
    """The "simulation against the hardware" section: the fit, the fitted fidelity beside the thesis's
    tables (the held-out case predicted), what each effect explains, and which conclusions survive."""
    import pandas as pd

    from .ch5 import CASE_TITLES, THESIS_TABLES
    from .render import table_md

    held = fit["held_out"]
    scores = fit["scores"]
    search = fit["search"]
    lines = ["## Simulation against the hardware", "",
             "The simulated errors above are far below the thesis's hardware errors. The fidelity `hardware` adds "
             "the effects nobody measured, at the values a global search fitted to Tables 5.1-5.5 "
             f"(`{search['command']}`: {search['method']}, {search['evaluations']} candidates of "
             f"{len(fit['fit_cases']) * 3} runs of {search['t_final']:g} s, seed {search['seed']}, "
             f"{search['wall_s'] / 60:.0f} min on this machine). The objective is the RMS over the table entries of "
             "log10(simulated / thesis): 1 is a factor of 10 on average. The "
             f"{CASE_TITLES[held][1]} case (Table {CASE_TITLES[held][0]}) is held out of the fit and predicted.", ""]
    rows = [{"parameter": p["name"], "fitted": fit["best"][p["name"]], "searched": f"{p['low']:g} .. {p['high']:g}",
             "what": p["doc"]} for p in fit["parameters"]]
    lines += [table_md(pd.DataFrame(rows)), ""]
    ablation = []
    gap = scores["motor (before)"]["all"] - scores["fitted"]["all"]
    for name, s in scores.items():
        row = {"simulation": name, "RMS log10 error, all cases": s["all"], "fit cases": s["fit_cases"],
               f"{held} (held out)": s["held_out"]}
        if name.startswith("without"):
            row["share of the gap it closes [%]"] = (100 * (s["all"] - scores["fitted"]["all"]) / gap if gap > 0
                                                     else float("nan"))
        ablation.append(row)
    lines += ["How far each simulation is from the thesis's tables, and what each fitted effect contributes (the "
              "fit with that one effect off; its share: the error it adds back, over the whole gap from the `motor` "
              "fidelity to the fit; the shares need not add up to 100 %, the effects interact):", "",
              table_md(pd.DataFrame(ablation)), ""]
    sim = hardware_tables(outcomes)
    for case in CASES:
        number, title = CASE_TITLES[case]
        tag = " (held out of the fit: predicted)" if case == held else ""
        table_rows = []
        for i, name in enumerate(ROW_NAMES):
            row: dict[str, Any] = {"metric": name}
            for c in CONTROLLERS:
                row[f"{c.upper()} hardware"] = sim[case][c][i]
                row[f"{c.upper()} thesis"] = THESIS_TABLES[case][c][i]
            table_rows.append(row)
        lines += [f"### Table {number}: {title}{tag}", "", table_md(pd.DataFrame(table_rows)), ""]
        diverged = [f"- {c.upper()}: {outcomes[f'hw-{case}-{c}'].diverged}" for c in CONTROLLERS
                    if outcomes[f"hw-{case}-{c}"].diverged]
        lines += diverged + ([""] if diverged else [])
    motor = {case: {c: fit["entries"]["motor (before)"][(i * 3 + k) * 4:(i * 3 + k) * 4 + 4]
                    for k, c in enumerate(CONTROLLERS)} for i, case in enumerate(fit["cases"])}
    claim_rows = []
    for text, check in CLAIMS:
        thesis, hw, mo = _claim(check, THESIS_TABLES), _claim(check, sim), _claim(check, motor)
        verdict = "survives" if thesis and hw else ("not a thesis finding" if thesis is False else "does not survive")
        claim_rows.append({"conclusion of chapter 5": text, "thesis tables": thesis, "hardware fidelity": hw,
                           "motor fidelity": mo, "verdict": verdict})
    lines += ["### Which conclusions of chapter 5 survive", "",
              "A conclusion survives where the thesis's tables show it and so does the simulation that matches them "
              "(the `hardware` fidelity); the `motor` column shows whether it needed the hardware effects.", "",
              table_md(pd.DataFrame(claim_rows)), ""]
    return "\n".join(lines) + "\n"
