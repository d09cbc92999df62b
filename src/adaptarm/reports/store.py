"""The run store of a study: every run kept as ``runs/<label>/trace.parquet`` + ``summary.json``.

A run is saved as soon as it finishes (both files written atomically, the trace first; the summary
holds the trace's SHA-256), so an interrupted study continues where it stopped.  A stored run is
reused only if it is intact and is the run asked for:

* ``summary.json`` is readable JSON with the settings hash and controller of the run asked for;
* ``trace.parquet`` exists, its checksum equals the one in the summary (an edited trace, or one
  swapped with another run's, fails), it is readable, and the settings hash it carries is the same.

Anything else is warned about (:class:`StoreWarning`, naming the run and what is wrong) and the run
is recomputed; the cache never raises.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._io import atomic_write_text, dumps_strict
from ..errors import ParameterError, SimulationDiverged
from ..scenarios import get_scenario, settings_hash
from ..simulation.result import SimulationResult


class StoreWarning(UserWarning):
    """A stored run could not be reused (damaged, edited, swapped or stale) and is recomputed."""


@dataclass
class RunOutcome:
    """One run of a study: its result, or why it diverged; ``loaded`` when it came from the store."""

    label: str
    controller: str
    overrides: dict[str, Any]
    result: SimulationResult | None
    diverged: str | None = None
    loaded: bool = False


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _read_summary(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    try:
        text = path.read_text()
    except OSError as exc:
        return None, f"summary.json unreadable ({exc.strerror or exc})"
    except UnicodeDecodeError:
        return None, "summary.json is not text"
    if not text.strip():
        return None, "summary.json is empty"
    try:
        stored = json.loads(text)
    except json.JSONDecodeError as exc:
        return None, f"summary.json is not valid JSON ({exc.msg} at line {exc.lineno})"
    if not isinstance(stored, dict):
        return None, "summary.json is not a JSON object"
    return stored, None


def cached_run(folder: Path, digest: str, controller: str) -> tuple[RunOutcome | None, str | None]:
    """The stored run in ``folder`` if it is intact and has ``digest`` and ``controller``; else None and
    why not (None when nothing is stored there)."""
    summary_path, trace_path = folder / "summary.json", folder / "trace.parquet"
    if not summary_path.exists():
        return None, ("trace.parquet without its summary.json" if trace_path.exists() else None)
    stored, why = _read_summary(summary_path)
    if stored is None:
        return None, why
    if stored.get("settings_hash") != digest or stored.get("controller") != controller:
        return None, "stored for other settings or another controller"
    if stored.get("diverged") is True:
        if trace_path.exists():  # a run that diverged leaves no trace: a later run was cut before its summary
            return None, "a trace.parquet beside a record of divergence"
        message = stored.get("message")
        if not isinstance(message, str):
            return None, "diverged record without its message"
        return RunOutcome(folder.name, controller, {}, None, message, loaded=True), None
    if not trace_path.exists():
        return None, "trace.parquet is missing"
    checksum = stored.get("trace_sha256")
    if not isinstance(checksum, str):
        return None, "summary.json has no trace checksum (written by an older adaptarm)"
    try:
        actual = file_sha256(trace_path)
    except OSError as exc:
        return None, f"trace.parquet unreadable ({exc.strerror or exc})"
    if actual != checksum:
        return None, "trace.parquet does not match the checksum in summary.json (edited, truncated or swapped)"
    try:
        result = SimulationResult.load(folder)
    except Exception as exc:  # noqa: BLE001 - whatever a damaged file raises, the run is recomputed
        return None, f"trace.parquet unreadable ({type(exc).__name__}: {str(exc)[:120]})"
    if result.meta.get("settings_hash") != digest:
        return None, "trace.parquet was written for other settings"
    return RunOutcome(folder.name, controller, {}, result, loaded=True), None


def run_or_load(
    root: Path, label: str, scenario_name: str, controller: str, overrides: dict[str, Any], resume: bool
) -> RunOutcome:
    """Run one scenario (saving it under ``root/runs/label``), or load it if it is stored there intact
    with the same settings (see the module docstring); a stored run that cannot be reused is warned
    about and recomputed."""
    scenario = get_scenario(scenario_name)
    settings = scenario.settings(overrides)
    folder = root / "runs" / label
    digest = settings_hash(settings)
    if resume:
        outcome, why = cached_run(folder, digest, controller)
        if outcome is not None:
            outcome.label, outcome.overrides = label, overrides
            return outcome
        if why is not None:
            warnings.warn(f"runs/{label}: {why}; recomputing it", StoreWarning, stacklevel=2)
    for path in (folder, folder / "summary.json", folder / "trace.parquet"):
        if path.exists() and (path.is_dir() != (path == folder)):
            raise ParameterError("--out", f"{path} is in the way of a stored run ({'a file' if path == folder else 'a folder'}); "
                                          "remove it")
    try:
        result = scenario.run(settings, controller)
    except SimulationDiverged as exc:
        record = {"scenario": scenario.name, "controller": controller, "settings_hash": digest,
                  "settings": settings.model_dump(mode="json"), "diverged": True, "message": str(exc)}
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "trace.parquet").unlink(missing_ok=True)  # a previous run's trace is not this one
        atomic_write_text(folder / "summary.json", dumps_strict(record, indent=2) + "\n")
        return RunOutcome(label, controller, overrides, None, str(exc))
    result.save(folder)
    return RunOutcome(label, controller, overrides, result)
