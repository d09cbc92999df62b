"""Reading a TOML file the user gives (a hardware configuration, a sweep spec, a column map).

:func:`load_toml` is the one loader: whatever is wrong with the file (unreadable, not UTF-8 text, not
TOML, nested deeper than :data:`MAX_DEPTH`) is a :class:`~adaptarm.errors.ParameterError` named as the
command line names the file argument, with one line saying what is wrong; never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import ParameterError

MAX_DEPTH = 100  # arrays and tables nested deeper than this are refused (no configuration needs 10)


def _depth(value: Any, limit: int) -> int:
    """How deep ``value`` nests (a scalar 0, ``[1]`` 1, ``[[1]]`` 2), counted up to ``limit + 1``."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        node, level = stack.pop()
        if isinstance(node, dict):
            children = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        level += 1
        deepest = max(deepest, level)
        if deepest > limit:
            return deepest
        stack.extend((child, level) for child in children)
    return deepest


def load_toml(path: str | Path, name: str) -> dict[str, Any]:
    """The table of the TOML file ``path``; ``name`` is the file's argument as the command line calls it
    (``CONFIG``, ``SPEC``, ``--map``), which every refusal names.

    Raises
    ------
    ParameterError
        The file cannot be read, is not UTF-8 text, is not valid TOML, or nests arrays or tables
        deeper than :data:`MAX_DEPTH` levels.
    """
    import tomllib

    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ParameterError(name, f"cannot read {p}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(name, f"{p} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                   "a TOML file is UTF-8") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors write
    too_deep = f"{p} nests arrays or tables more than {MAX_DEPTH} levels deep; at most {MAX_DEPTH} are allowed"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(name, f"{p} is not valid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ParameterError(name, too_deep) from None
    if _depth(data, MAX_DEPTH + 1) > MAX_DEPTH + 1:  # the file's own table is one level
        raise ParameterError(name, too_deep)
    return data
