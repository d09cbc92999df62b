"""``adaptarm reproduce``: the chapter 4 study and the chapter 5 campaign in one report.

The orchestrator only: the chapters are :mod:`.ch4` and :mod:`.ch5`, the runs live in the run store
(:mod:`.store`), which reuses a stored run only if it is intact, and the figures and derived numbers in
the artifact cache (:mod:`.artifacts`), which remakes one only when what it is made from changed.  A
second call with nothing new to compute therefore reads and renders nothing it had; it says on stderr
(logger ``adaptarm.reports``, INFO) what it reused and what it made.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from rich.console import Console

from ..errors import ParameterError
from ..scenarios import QArmSettings, ThesisCh4Settings
from .artifacts import ArtifactCache
from .ch4 import chapter4_report
from .ch5 import campaign_report
from .common import plotly_asset
from .render import with_contents, write_report

log = logging.getLogger("adaptarm.reports")


def reproduce_thesis(
    out: Path, *, resume: bool = True, sensitivity: bool = True, console: Console | None = None,
    chapter5: bool = True, overrides: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Run the chapter 4 study (and the chapter 5 campaign) and write ``report.md``, ``report.html``
    and figures under ``out``.

    ``overrides`` apply to every run of the chapter(s) whose settings have that key (``t_final``,
    say); a key neither chapter knows is an error.  ``resume=False`` recomputes the runs; figures are
    then remade where a run's trace changed.
    """
    overrides = dict(overrides or {})
    for key in overrides:
        if key not in ThesisCh4Settings.model_fields and key not in QArmSettings.model_fields:
            raise ParameterError(key, "unknown setting for reproduce: not a thesis-ch4 or qarm-<case> setting")
    ch4_overrides = {k: v for k, v in overrides.items() if k in ThesisCh4Settings.model_fields}
    ch5_overrides = {k: v for k, v in overrides.items() if k in QArmSettings.model_fields and k != "case"}
    console = console or Console()
    root = Path(out)
    cache = ArtifactCache(root)
    outcomes, md = chapter4_report(root, resume=resume, sensitivity=sensitivity, console=console, overrides=ch4_overrides,
                                   cache=cache)
    runs = list(outcomes.values())
    if chapter5:
        outcomes5, _, md5 = campaign_report(root, resume=resume, sensitivity=sensitivity, console=console,
                                            overrides=ch5_overrides, cache=cache)
        runs += list(outcomes5.values())
        md = md + "\n" + md5.replace("# adaptarm: thesis chapter 5", "# Thesis chapter 5", 1)
    paths = {"markdown": root / "report.md", "html": root / "report.html"}
    title = "# adaptarm: thesis chapters 4 and 5 reproduced"
    body = md.replace("# adaptarm: thesis chapter 4 reproduced", "# Thesis chapter 4", 1)
    write_report(with_contents(title + "\n\n" + body), paths["markdown"], paths["html"], title.removeprefix("# "), math=True,
                 interactive=cache.twins, scripts=(plotly_asset(cache),))
    loaded = sum(1 for o in runs if o.loaded)
    log.info("reproduce: runs: %d loaded from the store, %d computed; %s", loaded, len(runs) - loaded, cache.summary())
    return paths
