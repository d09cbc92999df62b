"""``adaptarm reproduce``: the chapter 4 study and the chapter 5 campaign in one report.

The orchestrator only: the chapters are :mod:`.ch4` and :mod:`.ch5`, the runs live in the run store
(:mod:`.store`), which reuses a stored run only if it is intact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from ..errors import ParameterError
from ..scenarios import QArmSettings, ThesisCh4Settings
from .ch4 import chapter4_report
from .ch5 import campaign_report
from .render import write_report


def reproduce_thesis(
    out: Path, *, resume: bool = True, sensitivity: bool = True, console: Console | None = None,
    chapter5: bool = True, overrides: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Run the chapter 4 study (and the chapter 5 campaign) and write ``report.md``, ``report.html``
    and figures under ``out``.

    ``overrides`` apply to every run of the chapter(s) whose settings have that key (``t_final``,
    say); a key neither chapter knows is an error.
    """
    overrides = dict(overrides or {})
    for key in overrides:
        if key not in ThesisCh4Settings.model_fields and key not in QArmSettings.model_fields:
            raise ParameterError(key, "unknown setting for reproduce: not a thesis-ch4 or qarm-<case> setting")
    ch4_overrides = {k: v for k, v in overrides.items() if k in ThesisCh4Settings.model_fields}
    ch5_overrides = {k: v for k, v in overrides.items() if k in QArmSettings.model_fields and k != "case"}
    console = console or Console()
    root = Path(out)
    _, md = chapter4_report(root, resume=resume, sensitivity=sensitivity, console=console, overrides=ch4_overrides)
    if chapter5:
        _, _, md5 = campaign_report(root, resume=resume, sensitivity=sensitivity, console=console, overrides=ch5_overrides)
        md = md + "\n" + md5.replace("# adaptarm: thesis chapter 5", "# Thesis chapter 5", 1)
    paths = {"markdown": root / "report.md", "html": root / "report.html"}
    write_report(md, paths["markdown"], paths["html"], "adaptarm: thesis chapters 4 and 5 reproduced")
    return paths
