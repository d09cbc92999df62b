"""Atomic file writes: a reader never sees a half-written result."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a written file follows the umask as open() would
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _finite(obj: object) -> object:
    """``obj`` with every non-finite float (NaN, inf) replaced by None, recursively."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def dumps_strict(obj: object, **kwargs: object) -> str:
    """Strict JSON (RFC 8259): a number that is not finite is written as ``null``, never ``NaN``."""
    import json

    return json.dumps(_finite(obj), allow_nan=False, **kwargs)  # type: ignore[arg-type]


# -- reading files that may be anything ---------------------------------------------------------------
# A path that should hold a small regular file may be a FIFO (open blocks), a link to /dev/zero (a read
# never ends), a folder, or far larger than it should be.  These helpers look before they read.


def not_regular_file(path: str | Path) -> str | None:
    """Why ``path`` is not a regular file one may open and read to its end (None when it is one):
    ``os.stat`` follows links, so a link to ``/dev/zero`` is a character device."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if stat.S_ISREG(mode):
        return None
    kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
             (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))
    kind = next((name for test, name in kinds if test(mode)), None)
    return f"is {kind}, not a regular file" if kind else "is not a regular file"


def _open_regular(path: str | Path) -> int:
    """A file descriptor on ``path`` if it is a regular file (else ``ValueError`` saying what it is);
    opened without blocking, so a FIFO put there after the check cannot hang the reader."""
    import stat

    os.stat(path)  # OSError (FileNotFoundError, PermissionError) as an open would raise it
    why = not_regular_file(path)
    if why is not None:
        raise ValueError(why)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # swapped between the check and the open
            raise ValueError("is not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_regular_bytes(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes`` bytes; ``ValueError`` (saying why)
    for anything else, ``OSError`` when it cannot be read."""
    fd = _open_regular(path)
    with os.fdopen(fd, "rb") as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ValueError(f"is larger than {max_bytes:,} bytes")
    return data


def regular_file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a regular file's content; ``ValueError`` when ``path`` is not a regular file."""
    import hashlib

    digest = hashlib.sha256()
    fd = _open_regular(path)
    with os.fdopen(fd, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def loads_json_text(data: bytes) -> object:
    """JSON from UTF-8 bytes; ``ValueError`` saying what is wrong (not UTF-8, not JSON, nested too deep)."""
    import json

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"is not UTF-8 text (byte {exc.start})") from None
    if not text.strip():
        raise ValueError("is empty")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise ValueError("is nested too deep to be read") from None
