"""Loading a README example block (``<!-- example: NAME -->`` before a ```python fence) as a module that is
importable by name, as a user's file would be (the compiled engine caches only importable kernels)."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType

README = Path(__file__).resolve().parents[1] / "README.md"


def load_readme_example(marker: str, module_name: str, folder: Path) -> ModuleType:
    """Write the README's ``marker`` block to ``folder/module_name.py`` and import it as ``module_name``
    (left in ``sys.modules``: the caller removes it)."""
    block = re.search(rf"<!-- example: {re.escape(marker)} -->\n```python\n(.*?)```", README.read_text(), re.S)
    assert block, f"the README lost its {marker} example"
    path = folder / f"{module_name}.py"
    path.write_text(block.group(1))
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module
