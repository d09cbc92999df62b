"""Logs recorded elsewhere: CSV and MATLAB ``.mat`` files read through a column map.

A column map says which source signal is each of the run log's columns (:func:`adaptarm.hardware.log.columns`)
and what run it was, so that an imported file becomes the same :class:`~adaptarm.simulation.result.SimulationResult`
as a native log.  It is a TOML file (or the same as a dict)::

    scenario = "qarm-deficiency60"      # what ran: rebuilds the controller and the plant's chain
    controller = "pac"
    [settings]                          # optional: the run's settings, as with --set
    rate_hz = 500.0
    [columns]                           # log column = source signal
    t = "time"
    q = ["q_shoulder", "q_elbow"]       # a group: q1, q2
    tau1 = "tau(:,1)"
    current2 = "data(5,:)"
    [scale]                             # optional factors, e.g. degrees to radians
    q = 0.017453292519943295

Source signals:

* CSV: a column name of the file's header.
* ``.mat`` (MATLAB v7 or older; scipy reads them): a variable, a field path into a struct
  (``logsout.tau.signals.values``), a struct array element (``sim.signals(2).values``), with
  MATLAB's 1-based indexing of a matrix: ``data(3,:)`` (Simulink "To File": time in row 1, one row
  per signal), ``tau(:,2)`` ("To Workspace" as an array or a "Structure With Time"'s
  ``signals.values``).  MATLAB ``timeseries`` objects and v7.3 (HDF5) files cannot be read: save as
  "Structure With Time" or "Array", with ``save -v7``.

Required: ``t``, ``q1..qn`` and ``tau1..taun`` (the commanded torque).  Left out, ``dq`` is the
gradient of ``q``, ``qd``/``dqd`` and ``delta`` are the scenario's reference and effectiveness at ``t``,
stage flags are 0 and the other columns NaN; ``meta["import"]["filled"]`` says which.  A map that
names a signal the file lacks, or a log column that does not exist, is refused naming it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from .._toml import load_toml
from ..errors import ParameterError
from ..hardware.log import GROUPS_PER_JOINT, SCALARS, columns, result_from_table
from ..simulation.result import SimulationResult

_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\(([^()]*)\))?$")
_FLAG_COLUMNS = ("saturation", "rate_limit", "missed", "bound_hits")


def load_column_map(source: str | Path | dict[str, Any]) -> dict[str, Any]:
    """A column map from a TOML file (or a dict), checked: ``scenario``, ``controller``, ``columns``."""
    if isinstance(source, dict):
        cmap = dict(source)
    else:
        cmap = load_toml(source, "--map")
    unknown = set(cmap) - {"scenario", "controller", "settings", "columns", "scale"}
    if unknown:
        raise ParameterError("--map", f"unknown key {sorted(unknown)[0]!r}; a column map has scenario, controller, "
                                      "settings, columns and scale")
    for key in ("scenario", "controller"):
        if not isinstance(cmap.get(key), str):
            raise ParameterError(f"map.{key}", "is required (a string): the run the file records")
    if not isinstance(cmap.get("columns"), dict) or not cmap["columns"]:
        raise ParameterError("map.columns", "is required: a table of log column = source signal")
    for key in ("settings", "scale"):
        if not isinstance(cmap.setdefault(key, {}), dict):
            raise ParameterError(f"map.{key}", "must be a table")
    return cmap


def _expand(cmap: dict[str, Any], n: int, n_state: int, n_bounded: int) -> tuple[dict[str, str], dict[str, float]]:
    """Each log column the map names, with its source and scale (groups ``q = [..]`` expanded)."""
    valid = set(columns(n, n_state, n_bounded)) | {f"tau_applied{j + 1}" for j in range(n)}
    groups = set(GROUPS_PER_JOINT) | {"x", "tau_applied", "bound_hits"}
    out: dict[str, str] = {}
    for key, value in cmap["columns"].items():
        if isinstance(value, list):
            if key not in groups:
                raise ParameterError(f"map.columns.{key}", f"a list maps a group ({', '.join(sorted(groups))}), not {key!r}")
            names = [f"{key}{j + 1}" for j in range(len(value))]
            values = value
        else:
            names, values = [key], [value]
        for name, src in zip(names, values, strict=True):
            if name not in valid:
                raise ParameterError(f"map.columns.{name}", f"is not a log column for {n} joints; valid: t, q1..q{n}, "
                                                            "dq, qd, dqd, tau, tau_applied, current, duty, delta, ... "
                                                            "(see adaptarm.hardware.log.columns)")
            if not isinstance(src, str) or not src:
                raise ParameterError(f"map.columns.{name}", f"must name a source signal (a string), got {src!r}")
            if name in out:
                raise ParameterError(f"map.columns.{name}", "is mapped twice (by a group and on its own, or twice)")
            out[name] = src
    scale: dict[str, float] = {}
    for key, factor in cmap["scale"].items():
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not np.isfinite(factor) or factor == 0:
            raise ParameterError(f"map.scale.{key}", f"must be a finite, non-zero number, got {factor!r}")
        hits = [c for c in out if c == key or (re.fullmatch(rf"{re.escape(key)}\d+", c) and key in groups)]
        if not hits:
            raise ParameterError(f"map.scale.{key}", "scales a column the map does not name")
        for c in hits:
            scale[c] = float(factor)
    return out, scale


def _matlab_index(text: str, size: int) -> Any:
    """One MATLAB index (1-based, ``:``, ``a:b``, ``end``) as a Python one."""
    text = text.strip()
    if text == ":":
        return slice(None)

    def one(part: str) -> int:
        part = part.strip()
        k = size if part == "end" else int(part)
        if not 1 <= k <= size:
            raise IndexError(f"index {part} outside 1..{size}")
        return k - 1

    if ":" in text:
        lo, hi = text.split(":", 1)
        return slice(one(lo), one(hi) + 1)
    return one(text)


def _mat_signal(data: dict[str, Any], expr: str) -> np.ndarray:
    """The signal ``expr`` of a loaded ``.mat`` file (field path, struct array element, 1-based indices)."""
    node: Any = data
    for token in expr.split("."):
        m = _INDEX.match(token.strip())
        if m is None:
            raise KeyError(f"cannot parse {token!r}")
        name, args = m.group(1), m.group(2)
        if not isinstance(node, dict) or name not in node:
            have = ", ".join(sorted(k for k in node if not k.startswith("__"))) if isinstance(node, dict) else type(node).__name__
            raise KeyError(f"{name!r} not found (there: {have})")
        node = node[name]
        if args is None:
            continue
        parts = args.split(",")
        if isinstance(node, dict):  # scipy reads a 1-element struct array as the struct itself
            if all(p.strip() in ("1", ":", "end") for p in parts):
                continue
            raise KeyError(f"{token!r}: {name} is a single struct, not an array of them")
        if isinstance(node, list):  # a struct array: signals(2), signals(1,2)
            singles = [p for p in parts if p.strip() not in ("1",)]
            if len(parts) > 2 or len(singles) > 1:
                raise KeyError(f"{token!r}: a struct array takes one index (or (1,k), (k,1))")
            node = node[_matlab_index((singles or parts)[0], len(node))]
            continue
        arr = np.asarray(node)
        if arr.ndim == 1 and len(parts) == 1:
            node = arr[_matlab_index(parts[0], arr.shape[0])]
        elif arr.ndim == 1 and len(parts) == 2:
            # scipy squeezes an N x 1 or 1 x N matrix to a vector: read it the way that selects a signal
            picks = []
            for shaped, rows, cols in ((arr[:, None], arr.shape[0], 1), (arr[None, :], 1, arr.shape[0])):
                try:
                    picks.append(np.atleast_1d(shaped[_matlab_index(parts[0], rows), _matlab_index(parts[1], cols)]))
                except IndexError:
                    continue
            if not picks:
                raise IndexError(f"{token!r}: index outside a vector of {arr.shape[0]}")
            node = max(picks, key=len)
        elif arr.ndim == 2 and len(parts) == 2:
            node = arr[_matlab_index(parts[0], arr.shape[0]), _matlab_index(parts[1], arr.shape[1])]
        else:
            raise KeyError(f"{token!r}: {len(parts)} indices for an array of shape {arr.shape}")
    arr = np.asarray(node)
    if arr.dtype == bool:  # a MATLAB logical (a flag)
        arr = arr.astype(float)
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number):
        raise KeyError(f"{expr!r} is not numeric (a struct or a MATLAB object: index into it, e.g. .signals.values)")
    arr = np.squeeze(arr.astype(float))
    if arr.ndim != 1:
        raise KeyError(f"{expr!r} has shape {np.shape(node)}: select one signal, e.g. {expr}(:,1)")
    return arr


def _read_mat(path: Path) -> dict[str, Any]:
    from scipy.io import loadmat

    try:
        return loadmat(str(path), simplify_cells=True)
    except NotImplementedError:
        raise ParameterError("LOG", f"{path} is a MATLAB v7.3 (HDF5) file, which scipy cannot read: "
                                    "save it with save(..., '-v7')") from None
    except Exception as exc:  # noqa: BLE001 - scipy raises many kinds (MatReadError, IndexError...) on a bad file
        raise ParameterError("LOG", f"{path} is not a readable .mat file ({type(exc).__name__}: {exc})") from None


def import_log(path: str | Path, column_map: str | Path | dict[str, Any]) -> SimulationResult:
    """A CSV or ``.mat`` file as the :class:`SimulationResult` of a native log (module docstring).

    Examples
    --------
    >>> import numpy as np, pandas as pd, tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> t = np.arange(0.0, 1.0, 0.002)
    >>> pd.DataFrame({"time": t, "a": 0.1 * t, "b": 0 * t, "u": 0 * t, "v": 0 * t}).to_csv(folder / "run.csv", index=False)
    >>> cmap = {"scenario": "qarm-deficiency60", "controller": "pd",
    ...         "columns": {"t": "time", "q": ["a", "b"], "tau": ["u", "v"]}}
    >>> log = import_log(folder / "run.csv", cmap)
    >>> log.q.shape, log.meta["import"]["format"]
    ((500, 2), 'csv')
    """
    import pandas as pd

    from ..scenarios import get_scenario

    path = Path(path)
    cmap = load_column_map(column_map)
    try:
        scenario = get_scenario(cmap["scenario"])
        scenario.check_controller(cmap["controller"])
    except ParameterError as exc:
        raise ParameterError(f"map.{exc.parameter if exc.parameter == 'controller' else 'scenario'}", exc.message) from None
    try:
        settings = scenario.settings(cmap["settings"])
        setup = scenario.build(settings, cmap["controller"])
    except ParameterError as exc:
        raise ParameterError(f"map.settings.{exc.parameter}", exc.message) from None
    n, n_state, n_bounded = setup.model.n_joints, setup.controller.n_state, int(setup.controller.n_delta)
    wanted, scale = _expand(cmap, n, n_state, n_bounded)
    from ..actuators.chain import PWMActuation

    currents = [c for c in wanted if c.startswith("current")]
    if currents and not isinstance(setup.effectiveness, PWMActuation):
        raise ParameterError(f"map.columns.{currents[0]}", f"{cmap['scenario']!r} (at its fidelity) has no motor whose Kt "
                                                          "turns a current into torque: map tau_applied instead")
    for name in ("t", *(f"q{j + 1}" for j in range(n)), *(f"tau{j + 1}" for j in range(n))):
        if name not in wanted:
            raise ParameterError(f"map.columns.{name}", "is required (t, q1..qn and tau1..taun)")
    suffix = path.suffix.lower()
    if not path.is_file():
        raise ParameterError("LOG", f"{path} is not a file")
    signals: dict[str, np.ndarray] = {}
    if suffix == ".csv":
        try:
            frame = pd.read_csv(path)
        except (OSError, ValueError, pd.errors.ParserError) as exc:
            raise ParameterError("LOG", f"{path} is not a readable CSV file: {exc}") from None
        for name, src in wanted.items():
            if src not in frame.columns:
                raise ParameterError(f"map.columns.{name}", f"names {src!r}, which {path.name} lacks "
                                                            f"(its columns: {', '.join(map(str, frame.columns[:20]))})")
            try:
                signals[name] = frame[src].to_numpy(dtype=float)
            except (TypeError, ValueError):
                raise ParameterError(f"map.columns.{name}", f"column {src!r} of {path.name} is not numeric") from None
        fmt = "csv"
    elif suffix == ".mat":
        data = _read_mat(path)
        for name, src in wanted.items():
            try:
                signals[name] = _mat_signal(data, src)
            except (KeyError, IndexError, ValueError) as exc:
                raise ParameterError(f"map.columns.{name}", f"names {src!r}, which {path.name} lacks: "
                                                            f"{exc.args[0] if exc.args else exc}") from None
        fmt = "mat"
    else:
        raise ParameterError("LOG", f"{path.name}: import reads .csv and .mat files, got {suffix or 'no suffix'!r}")
    lengths = {k: v.shape[0] for k, v in signals.items()}
    if len(set(lengths.values())) != 1:
        first = next(iter(lengths))
        odd = next(k for k, v in lengths.items() if v != lengths[first])
        raise ParameterError(f"map.columns.{odd}", f"has {lengths[odd]} samples, {first} has {lengths[first]}")
    for name, factor in scale.items():
        signals[name] = signals[name] * factor
    t = signals["t"]
    if t.shape[0] < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ParameterError("map.columns.t", "must be finite and strictly increasing, with at least 2 samples")
    return _as_native(signals, t, setup, cmap, (n, n_state, n_bounded), {"source": str(path), "format": fmt,
                                                                        "columns": wanted})


def _as_native(signals: dict[str, np.ndarray], t: np.ndarray, setup: Any, cmap: dict[str, Any],
               sizes: tuple[int, int, int], source: dict[str, Any]) -> SimulationResult:
    """The native log's table for these signals, with what the file lacks filled in (and said)."""
    import pandas as pd

    n, n_state, n_bounded = sizes
    cols = columns(n, n_state, n_bounded)
    table = {c: np.full(t.shape[0], np.nan) for c in cols}
    filled: dict[str, str] = {}
    for c in cols:
        if c in signals:
            table[c] = signals[c]
    for c in _FLAG_COLUMNS:
        width = n_bounded if c == "bound_hits" else n
        for name in ([c] if c in SCALARS else [f"{c}{j + 1}" for j in range(width)]):
            if name not in signals:
                table[name] = np.zeros(t.shape[0])
                filled.setdefault(c, "0 (not in the file)")
    q = np.column_stack([table[f"q{j + 1}"] for j in range(n)])
    if not all(f"dq{j + 1}" in signals for j in range(n)):
        dq = np.gradient(q, t, axis=0)
        for j in range(n):
            if f"dq{j + 1}" not in signals:
                table[f"dq{j + 1}"] = dq[:, j]
        filled["dq"] = "the gradient of q"
    ref = setup.trajectory.evaluate_many(t)
    for k, group in enumerate(("qd", "dqd")):
        if not all(f"{group}{j + 1}" in signals for j in range(n)):
            for j in range(n):
                if f"{group}{j + 1}" not in signals:
                    table[f"{group}{j + 1}"] = ref[k][:, j]
            filled[group] = "the scenario's reference at t"
    if not all(f"delta{j + 1}" in signals for j in range(n)):
        eff = setup.effectiveness
        lam = getattr(eff, "effectiveness", eff)
        delta = np.array([lam.delta(float(tk)) for tk in t])
        for j in range(n):
            if f"delta{j + 1}" not in signals:
                table[f"delta{j + 1}"] = delta[:, j]
        filled["delta"] = "the scenario's effectiveness at t"
    info = {"config": {"scenario": cmap["scenario"], "controller": cmap["controller"], "settings": cmap["settings"]},
            "n_joints": n, "n_state": n_state, "n_bounded": n_bounded, "status": "imported"}
    res = result_from_table(pd.DataFrame(table), info, where=source["source"])
    if any(f"tau_applied{j + 1}" in signals for j in range(n)):
        applied = np.column_stack([signals.get(f"tau_applied{j + 1}", np.full(t.shape[0], np.nan)) for j in range(n)])
        res.tau_applied = applied
    res.meta["import"] = {**source, "filled": filled}
    return res
