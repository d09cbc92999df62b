"""Reading a run's record, wherever it came from, as one :class:`~adaptarm.simulation.result.SimulationResult`.

:func:`read_log` takes

* a hardware run log folder (``run.json`` + ``log.arrow``, from ``adaptarm hw run``, any backend);
* a simulation trace folder (``trace.parquet`` + ``summary.json``, from ``adaptarm run --out``);
* a CSV or MATLAB ``.mat`` file with a column map (:mod:`adaptarm.logs.imports`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import ParameterError
from ..simulation.result import SimulationResult
from .imports import import_log, load_column_map


def log_kind(path: str | Path) -> str:
    """``"hardware"``, ``"simulation"`` or ``"import"`` for the record at ``path``, else a ParameterError."""
    p = Path(path)
    if p.is_dir():
        if (p / "run.json").is_file():
            return "hardware"
        if (p / "trace.parquet").is_file():
            return "simulation"
        raise ParameterError("LOG", f"{p} holds neither a hardware log (run.json, log.arrow) nor a simulation trace "
                                    "(trace.parquet)")
    if p.is_file() and p.suffix.lower() in (".csv", ".mat"):
        return "import"
    if p.is_file():
        raise ParameterError("LOG", f"{p.name}: a log is a folder (hw run, run --out) or a .csv / .mat file")
    raise ParameterError("LOG", f"{p} does not exist")


def read_log(path: str | Path, column_map: str | Path | dict[str, Any] | None = None) -> SimulationResult:
    """The record at ``path`` as a :class:`SimulationResult`; ``column_map`` is required for a CSV or
    ``.mat`` file and refused for a native log (whose columns are known)."""
    from ..hardware.log import load_log

    kind = log_kind(path)
    if kind == "import":
        if column_map is None:
            raise ParameterError("--map", f"{Path(path).name} is an imported file: give its column map (a TOML file; "
                                          "see adaptarm.logs.imports)")
        return import_log(path, column_map)
    if column_map is not None:
        raise ParameterError("--map", f"{path} is a native {kind} record: its columns are known, a column map is not used")
    if kind == "hardware":
        return load_log(path)
    try:
        return SimulationResult.load(path)
    except (OSError, KeyError, ValueError) as exc:
        raise ParameterError("LOG", f"{path}: the simulation trace cannot be read ({exc})") from None


__all__ = ["import_log", "load_column_map", "log_kind", "read_log"]
