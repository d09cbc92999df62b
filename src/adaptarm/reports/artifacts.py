"""What a report derives from its runs, kept between calls: figures (PNG and interactive) and the costly
numbers (the perfect-tracking integrals), each under a key of everything it is made from.

A report run again with nothing new reads its runs from the run store (:mod:`.store`) and, through this
cache, finds every figure and derived number it would make already on disk: it renders nothing.  Each
artifact is kept under a *key*, the SHA-256 of

* its inputs, as the caller names them (a figure: the SHA-256 of the run's trace, which holds every
  sample and the run's metadata, the figure's title and kind);
* the adaptarm version and the SHA-256 of the source of the code that makes it (the drawing modules of a
  figure, the whole package for a derived number), so that an edited plotting function or model is a
  changed input even before the version moves;
* the versions of the libraries that draw it (matplotlib, plotly).

The manifest ``cache/artifacts.json`` (under the report's folder) holds, per artifact, its key and the
SHA-256 of the file written.  An artifact is reused only when its key is the one asked for *and* its
file is a regular file with that content: a figure that was edited, truncated, deleted or swapped for
another is made again, never served.  A manifest that cannot be read is warned about
(:class:`ArtifactWarning`) and everything is made again; the cache never raises and never opens anything
but a regular file.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import warnings
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from .._io import atomic_write_bytes, atomic_write_text, loads_json_text, read_regular_bytes, regular_file_sha256

MANIFEST = Path("cache") / "artifacts.json"
MAX_MANIFEST_BYTES = 16 * 1024**2  # a few hundred entries of ~200 bytes; anything far larger is not ours
FORMAT = 1


class ArtifactWarning(UserWarning):
    """The artifact manifest could not be read; every figure and derived number is made again."""


@functools.cache
def source_digest(modules: tuple[str, ...]) -> str:
    """SHA-256 of the source files of ``modules`` (dotted names; a package stands for every ``.py`` file
    under it), in a stable order.

    Parameters
    ----------
    modules : tuple of str
        Importable module or package names, ``"adaptarm.analysis.plots"``, ``"adaptarm"``.

    Returns
    -------
    str
        Hex digest; a file that cannot be read counts by its name alone (its module imported, so it is
        there: this only guards a racing edit).
    """
    digest = hashlib.sha256()
    for name in modules:
        module = importlib.import_module(name)
        origin = Path(module.__file__ or "")
        files = sorted(origin.parent.rglob("*.py")) if origin.name == "__init__.py" else [origin]
        for path in files:
            digest.update(path.relative_to(origin.parent).as_posix().encode() + b"\0")
            try:
                digest.update(path.read_bytes())
            except OSError:
                pass
    return digest.hexdigest()


def artifact_key(kind: str, inputs: dict[str, Any], code: Iterable[str]) -> str:
    """The key an artifact is kept under: its kind, its inputs, the adaptarm version, the source of
    ``code`` (module names) and the drawing libraries' versions (module docstring)."""
    from .. import __version__

    libraries: dict[str, str] = {}
    for name in ("matplotlib", "plotly"):
        try:
            libraries[name] = importlib.import_module(name).__version__
        except ImportError:  # plotly is a dependency; a missing one is reported where it is needed
            libraries[name] = "missing"
    blob = json.dumps({"format": FORMAT, "kind": kind, "inputs": inputs, "adaptarm": __version__,
                       "code": source_digest(tuple(sorted(code))), "libraries": libraries},
                      sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()


class ArtifactCache:
    """The figures and derived numbers of one report folder (module docstring).

    Parameters
    ----------
    root : Path
        The report's folder; artifact names are paths relative to it (``ch5/figures/x.png``).

    Attributes
    ----------
    made, reused : collections.Counter
        Per kind (``figure``, ``interactive``, ``numbers``, ``asset``), how many artifacts this object
        made and how many it found intact on disk.
    twins : dict
        PNG -> its interactive figure's script (paths relative to the root), as the HTML report links them.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.made: Counter[str] = Counter()
        self.reused: Counter[str] = Counter()
        self.twins: dict[str, str] = {}
        self._entries = self._read_manifest()

    # -- the manifest --------------------------------------------------------------------------------
    def _read_manifest(self) -> dict[str, dict[str, str]]:
        path = self.root / MANIFEST
        try:
            stored = loads_json_text(read_regular_bytes(path, MAX_MANIFEST_BYTES))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            warnings.warn(f"{MANIFEST.as_posix()} {why}; every figure is made again", ArtifactWarning, stacklevel=3)
            return {}
        entries = stored.get("artifacts") if isinstance(stored, dict) and stored.get("format") == FORMAT else None
        if not isinstance(entries, dict):
            warnings.warn(f"{MANIFEST.as_posix()} is not a manifest of this adaptarm; every figure is made again",
                          ArtifactWarning, stacklevel=3)
            return {}
        return {str(k): v for k, v in entries.items()
                if isinstance(v, dict) and isinstance(v.get("key"), str) and isinstance(v.get("sha256"), str)}

    def _write_manifest(self) -> None:
        atomic_write_text(self.root / MANIFEST, json.dumps({"format": FORMAT, "artifacts": self._entries},
                                                           indent=1, sort_keys=True) + "\n")

    # -- artifacts -----------------------------------------------------------------------------------
    def intact(self, name: str, key: str) -> bool:
        """Whether artifact ``name`` is on disk with key ``key`` and the content the manifest records."""
        entry = self._entries.get(name)
        if entry is None or entry["key"] != key:
            return False
        try:
            return regular_file_sha256(self.root / name) == entry["sha256"]
        except (OSError, ValueError):  # missing, unreadable, or not a regular file
            return False

    def file(self, name: str, kind: str, key: str | None, make: Callable[[], bytes]) -> Path:
        """The artifact ``name`` (a path relative to the root), reused when intact under ``key``, else
        made by ``make()`` (its bytes), written atomically and recorded.

        Parameters
        ----------
        name : str
            Relative path of the file.
        kind : str
            What it is, for the counts (``figure``, ``interactive``, ``asset``).
        key : str or None
            :func:`artifact_key` of what it is made from; None: not known, the artifact is made every
            time and never recorded (so never reused).
        make : callable
            Returns the file's bytes; called only when the artifact must be made.

        Returns
        -------
        Path
            The file.
        """
        path = self.root / name
        if key is not None and self.intact(name, key):
            self.reused[kind] += 1
            return path
        if path.is_dir():  # os.replace cannot put a file there: say so before drawing anything
            from ..errors import ParameterError

            raise ParameterError("--out", f"{path} is in the way of a figure (a folder); remove it")
        data = make()
        atomic_write_bytes(path, data)
        if key is None:
            self._entries.pop(name, None)
        else:
            self._entries[name] = {"key": key, "sha256": hashlib.sha256(data).hexdigest()}
        self._write_manifest()  # after each one: an interrupted report keeps what it made
        self.made[kind] += 1
        return path

    def numbers(self, name: str, key: str, compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """A JSON object of derived numbers (``cache/<name>.json``), reused when intact under ``key``,
        else ``compute()``-d and stored (non-finite floats as ``null``; callers read them back as NaN)."""
        from .._io import dumps_strict

        rel = (Path("cache") / f"{name}.json").as_posix()
        if self.intact(rel, key):
            try:
                value = loads_json_text(read_regular_bytes(self.root / rel, MAX_MANIFEST_BYTES))
            except (OSError, ValueError):
                value = None
            if isinstance(value, dict):
                self.reused["numbers"] += 1
                return value
        value = compute()
        data = (dumps_strict(value, sort_keys=True) + "\n").encode()
        atomic_write_bytes(self.root / rel, data)
        self._entries[rel] = {"key": key, "sha256": hashlib.sha256(data).hexdigest()}
        self._write_manifest()
        self.made["numbers"] += 1
        return value

    def summary(self) -> str:
        """One line: what was reused and what was made, per kind (``figures: 24 reused, 0 made; ...``)."""
        names = {"figure": "figures", "interactive": "interactive figures", "numbers": "derived numbers",
                 "asset": "script files"}
        parts = [f"{names.get(k, k)}: {self.reused[k]} reused, {self.made[k]} made"
                 for k in sorted({*self.made, *self.reused}, key=lambda k: list(names).index(k) if k in names else 99)]
        return "; ".join(parts) if parts else "no figures"
