"""The run store of a study: every run kept as ``runs/<label>/trace.parquet`` + ``summary.json``.

A run is saved as soon as it finishes (both files written atomically, the trace first; the summary
holds the trace's SHA-256), so an interrupted study continues where it stopped.  A stored run is
reused only if it is intact and is the run asked for:

* ``summary.json`` is a regular file of readable JSON with the settings hash and controller of the run
  asked for, and its *run key*: the settings, the content (SHA-256) of every input file that decides
  the run (:func:`input_files`: the URDF of a ``urdf:`` or URDF scenario, the fitted hardware effects
  ``qarm_hardware_fit.json`` of the QArm's ``hardware`` fidelity) and the adaptarm version;
* ``trace.parquet`` is a regular file, its checksum equals the one in the summary (an edited trace, or
  one swapped with another run's, fails), it is readable, and the settings hash and run key it carries
  are the same.

Anything else is warned about (:class:`StoreWarning`, naming the run and what is wrong: a stale run
says which input file changed) and the run is recomputed; the cache never raises, and never opens a
file that is not a regular one (a FIFO, a link to ``/dev/zero``), so it cannot hang.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._io import atomic_write_text, dumps_strict, loads_json_text, not_regular_file, read_regular_bytes, regular_file_sha256
from ..errors import ParameterError, SimulationDiverged
from ..scenarios import get_scenario, settings_hash
from ..simulation.result import SimulationResult


class StoreWarning(UserWarning):
    """A stored run could not be reused (damaged, edited, swapped or stale) and is recomputed."""


@dataclass
class RunOutcome:
    """One run of a study: its result, or why it diverged; ``loaded`` when it came from the store;
    ``trace_sha256``, the content of its stored trace (what its figures are made from, :mod:`.artifacts`)."""

    label: str
    controller: str
    overrides: dict[str, Any]
    result: SimulationResult | None
    diverged: str | None = None
    loaded: bool = False
    trace_sha256: str | None = None


MAX_SUMMARY_BYTES = 64 * 1024**2  # a summary is a few kB; anything far larger is not one


def file_sha256(path: Path) -> str:
    """SHA-256 of a regular file (``ValueError`` for a FIFO, a device, a folder: they are never read)."""
    return regular_file_sha256(path)


# -- what determines a run ---------------------------------------------------------------------------


def _values(scenario: Any, settings: Any, name: str) -> set[Any] | None:
    """The values setting ``name`` takes in ``settings`` (a settings model, a mapping, or a list of
    them: every run of a sweep); None when any value is possible (no settings given)."""
    if settings is None:
        return None
    default = None
    model = getattr(scenario, "settings_model", None)
    field = getattr(model, "model_fields", {}).get(name) if model is not None else None
    if field is not None:
        default = field.default
    try:
        default = scenario.default_settings().get(name, default)
    except Exception:  # noqa: BLE001 - a plugin's defaults: the field's default stands
        pass
    found = set()
    for s in settings if isinstance(settings, (list, tuple)) else [settings]:
        value = s.get(name, default) if isinstance(s, dict) else getattr(s, name, default)
        found.add(json.dumps(value, sort_keys=True, default=str) if isinstance(value, (list, dict)) else value)
    return found


def input_files(scenario: Any, settings: Any = None) -> dict[str, Path]:
    """Every file whose content decides the runs of ``scenario`` with ``settings`` (a settings model, a
    mapping, or a list of them; None: any settings), by role: ``urdf`` (the arm of a URDF scenario),
    ``hardware_fit`` (the fitted hardware effects, when the QArm's ``hardware`` fidelity is used), and
    whatever a scenario names itself through an ``input_files(settings)`` method."""
    files: dict[str, Path] = {}
    hook = getattr(scenario, "input_files", None)
    if callable(hook):
        files.update({str(role): Path(path) for role, path in dict(hook(settings)).items()})
    from ..scenarios.urdf_arm import UrdfArmScenario

    if isinstance(scenario, UrdfArmScenario):
        files.setdefault("urdf", Path(scenario.path))
    from ..scenarios import qarm_ch5

    if isinstance(scenario, qarm_ch5.QArmScenario):
        fidelity = _values(scenario, settings, "fidelity")
        if fidelity is None or "hardware" in fidelity:
            files.setdefault("hardware_fit", Path(qarm_ch5.HARDWARE_FIT_PATH))  # looked up now: tests move it
    return files


def input_digests(files: dict[str, Path]) -> dict[str, dict[str, str]]:
    """``{role: {"file": name, "sha256": hex}}`` of ``files``.  A missing or unreadable file is recorded
    as such (the run itself then says what it needs); one that is not a regular file (a FIFO, a device)
    is a ParameterError naming it."""
    out: dict[str, dict[str, str]] = {}
    for role, path in sorted(files.items()):
        try:
            digest = regular_file_sha256(path)
        except FileNotFoundError:
            digest = "missing"
        except OSError as exc:
            digest = f"unreadable ({exc.strerror or exc})"
        except ValueError as exc:
            raise ParameterError(role, f"{path} {exc}") from None
        out[role] = {"file": path.name, "sha256": digest}
    return out


def run_key(settings_digest: str, inputs: dict[str, dict[str, str]]) -> str:
    """The key a stored run is kept under: its settings, the content of its input files, the version."""
    from .. import __version__

    blob = json.dumps({"settings": settings_digest, "inputs": {r: v["sha256"] for r, v in inputs.items()},
                       "adaptarm": __version__}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:32]


def _stale(stored: dict[str, Any], key: str, inputs: dict[str, dict[str, str]]) -> str | None:
    """Why a stored run of the right settings is not the run asked for (None when it is)."""
    from .. import __version__

    if stored.get("run_key") == key:
        return None
    if not isinstance(stored.get("run_key"), str):
        return "stored without a key of its input files and version (written by an older adaptarm)"
    version = stored.get("adaptarm_version")
    if version != __version__:
        return f"stored by adaptarm {str(version)[:40]}, this is {__version__}"
    before = stored.get("inputs") if isinstance(stored.get("inputs"), dict) else {}
    for role in sorted({*before, *inputs}):
        old, now = before.get(role), inputs.get(role)
        old_sha = old.get("sha256") if isinstance(old, dict) else None
        if now is None:
            return f"stored with an input file ({role}) this run does not have"
        if old_sha != now["sha256"]:
            return f"its input file {now['file']} ({role}) changed since the run was stored"
    return "stored under another run key"


def _read_summary(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    try:
        stored = loads_json_text(read_regular_bytes(path, MAX_SUMMARY_BYTES))
    except OSError as exc:
        return None, f"summary.json unreadable ({exc.strerror or exc})"
    except ValueError as exc:
        return None, f"summary.json {exc}"
    if not isinstance(stored, dict):
        return None, "summary.json is not a JSON object"
    return stored, None


def cached_run(folder: Path, digest: str, controller: str, key: str | None = None,
               inputs: dict[str, dict[str, str]] | None = None) -> tuple[RunOutcome | None, str | None]:
    """The stored run in ``folder`` if it is intact and has ``digest``, ``controller`` and run ``key``
    (:func:`run_key`; None: not checked); else None and why not (None when nothing is stored there)."""
    summary_path, trace_path = folder / "summary.json", folder / "trace.parquet"
    if not os.path.lexists(summary_path):
        return None, ("trace.parquet without its summary.json" if os.path.lexists(trace_path) else None)
    stored, why = _read_summary(summary_path)
    if stored is None:
        return None, why
    if stored.get("settings_hash") != digest or stored.get("controller") != controller:
        return None, "stored for other settings or another controller"
    if stored.get("diverged") is True and os.path.lexists(trace_path):
        # a run that diverged leaves no trace: a later run was cut before its summary
        return None, "a trace.parquet beside a record of divergence"
    if key is not None:
        stale = _stale(stored, key, inputs or {})
        if stale is not None:
            return None, stale
    if stored.get("diverged") is True:
        message = stored.get("message")
        if not isinstance(message, str):
            return None, "diverged record without its message"
        return RunOutcome(folder.name, controller, {}, None, message, loaded=True), None
    if not os.path.lexists(trace_path):
        return None, "trace.parquet is missing"
    checksum = stored.get("trace_sha256")
    if not isinstance(checksum, str):
        return None, "summary.json has no trace checksum (written by an older adaptarm)"
    odd = not_regular_file(trace_path)  # a FIFO would block the open, a link to /dev/zero never end
    if odd is not None:
        return None, f"trace.parquet {odd}"
    try:
        actual = file_sha256(trace_path)
    except OSError as exc:
        return None, f"trace.parquet unreadable ({exc.strerror or exc})"
    except ValueError as exc:
        return None, f"trace.parquet {exc}"
    if actual != checksum:
        return None, "trace.parquet does not match the checksum in summary.json (edited, truncated or swapped)"
    try:
        result = SimulationResult.load(folder)
    except Exception as exc:  # noqa: BLE001 - whatever a damaged file raises, the run is recomputed
        return None, f"trace.parquet unreadable ({type(exc).__name__}: {str(exc)[:120]})"
    if result.meta.get("settings_hash") != digest:
        return None, "trace.parquet was written for other settings"
    if key is not None and result.meta.get("run_key") != key:
        return None, "trace.parquet was written for other input files or another adaptarm version"
    return RunOutcome(folder.name, controller, {}, result, loaded=True, trace_sha256=actual), None


def run_or_load(
    root: Path, label: str, scenario_name: str, controller: str, overrides: dict[str, Any], resume: bool
) -> RunOutcome:
    """Run one scenario (saving it under ``root/runs/label``), or load it if it is stored there intact
    with the same run key: settings, input files' content, version (see the module docstring); a
    stored run that cannot be reused is warned about (saying why) and recomputed."""
    from .. import __version__

    scenario = get_scenario(scenario_name)
    settings = scenario.settings(overrides)
    folder = root / "runs" / label
    digest = settings_hash(settings)
    inputs = input_digests(input_files(scenario, settings))
    key = run_key(digest, inputs)
    stamp = {"run_key": key, "inputs": inputs, "adaptarm_version": __version__}
    if resume:
        outcome, why = cached_run(folder, digest, controller, key, inputs)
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
                  "settings": settings.model_dump(mode="json"), **stamp, "diverged": True, "message": str(exc)}
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "trace.parquet").unlink(missing_ok=True)  # a previous run's trace is not this one
        atomic_write_text(folder / "summary.json", dumps_strict(record, indent=2) + "\n")
        return RunOutcome(label, controller, overrides, None, str(exc))
    result.meta.update(stamp)  # in summary.json and in the trace's own metadata
    result.save(folder)
    return RunOutcome(label, controller, overrides, result, trace_sha256=file_sha256(folder / "trace.parquet"))
