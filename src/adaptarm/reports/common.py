"""What the chapter 4 and chapter 5 reports share: the metric rows, the perfect-tracking integrals of a
scenario (kept in the report's artifact cache) and the figures of a run, PNG and interactive (the
chapters import this module, never each other)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..analysis.perfect_tracking import TorqueIntegrals, perfect_tracking_integrals
from ..scenarios import get_scenario, settings_hash
from .artifacts import ArtifactCache, artifact_key

if TYPE_CHECKING:  # pragma: no cover
    from .interactive import Panel
    from .store import RunOutcome

ROWS = ("int e1^2 dt", "int e2^2 dt", "int tau1^2 dt", "int tau2^2 dt")


_PERFECT_CACHE: dict[str, TorqueIntegrals] = {}
PACKAGE = ("adaptarm",)  # a derived number depends on the models, trajectories, effectiveness: all the package


def derived_key(scenario_name: str, settings: Any, what: str, **inputs: Any) -> str:
    """The artifact key of numbers derived from a scenario's settings (not from a run): the scenario,
    its settings' hash, the content of its input files (:func:`.store.input_files`), ``inputs``, and
    the package's source and version (:func:`.artifacts.artifact_key`)."""
    from .store import input_digests, input_files

    scenario = get_scenario(scenario_name)
    files = input_digests(input_files(scenario, settings))
    return artifact_key(what, {"scenario": scenario_name, "settings": settings_hash(settings),
                               "input_files": {r: v["sha256"] for r, v in files.items()}, **inputs}, PACKAGE)


def perfect_tracking_for(
    scenario_name: str, overrides: dict[str, Any], controller: str, t_final: float | None = None,
    cache: ArtifactCache | None = None,
) -> TorqueIntegrals:
    """Perfect-tracking torque integrals of one scenario's true plant, trajectory and effectiveness.

    Parameters
    ----------
    scenario_name : str
        Registered scenario (``thesis-ch4``, ``qarm-<case>``).
    overrides : dict
        The run's ``--set`` overrides (plant, trajectory, effectiveness and horizon come from them).
    controller : str
        The run's controller, to build its setup.  The integrals do not depend on it, and results are
        cached per scenario, overrides and horizon, so the three controllers of a case share them.
    t_final : float, optional
        Horizon [s]; default: the settings' ``t_final``.
    cache : ArtifactCache, optional
        The report's artifact cache: integrals computed by an earlier call with the same inputs are read
        from it (``cache/perfect-<scenario>-<settings>-<T>s.json``), new ones are kept there.

    Returns
    -------
    TorqueIntegrals
        See :func:`adaptarm.analysis.perfect_tracking.perfect_tracking_integrals`.
    """
    scenario = get_scenario(scenario_name)
    settings = scenario.settings(overrides)
    horizon = float(settings.t_final) if t_final is None else float(t_final)  # type: ignore[attr-defined]
    # in this process too, keyed by everything they are made from (an input file edited between two
    # reports of one session is a new key)
    key = derived_key(scenario_name, settings, "perfect-tracking-integrals", t_final=horizon)
    if key in _PERFECT_CACHE and cache is None:
        return _PERFECT_CACHE[key]

    def compute() -> dict[str, Any]:
        known = _PERFECT_CACHE.get(key)  # computed by this process already: stored in this report's cache too
        if known is not None:
            return {"t_final": known.t_final, "applied": known.applied.tolist(), "commanded": known.commanded.tolist()}
        setup = scenario.build(settings, controller)
        pt = perfect_tracking_integrals(setup.model, setup.trajectory, setup.effectiveness, horizon)
        return {"t_final": pt.t_final, "applied": pt.applied.tolist(), "commanded": pt.commanded.tolist()}

    if cache is None:
        values = compute()
    else:
        # named by what it is, keyed by what it is made of: a changed input overwrites it, never adds one
        values = cache.numbers(f"perfect-{scenario_name}-{settings_hash(settings)[:16]}-{horizon:g}s", key, compute)
    _PERFECT_CACHE[key] = TorqueIntegrals(float(values["t_final"]), np.asarray(values["applied"], dtype=float),
                                          np.asarray(values["commanded"], dtype=float))
    return _PERFECT_CACHE[key]


def perfect_tracking_rows(perfect: TorqueIntegrals, columns: list[str], joints: tuple[str, ...]) -> list[dict[str, Any]]:
    """Table rows of the perfect-tracking integrals, applied then commanded, one per joint.

    Parameters
    ----------
    perfect : TorqueIntegrals
        The integrals over the run length.
    columns : list of str
        The table's value columns; those ending in ``ours`` get the integral (the same in each: it
        depends on plant, trajectory and effectiveness only), the thesis's get NaN (it has none).
    joints : tuple of str
        Joint names for the row labels.

    Returns
    -------
    list of dict
        Rows with a ``metric`` label and one entry per column.
    """
    rows = []
    for kind in ("applied", "commanded"):
        values = getattr(perfect, kind)
        for j, joint in enumerate(joints):
            row: dict[str, Any] = {"metric": f"perfect tracking: int tau{j + 1}^2 dt, {kind} ({joint})"}
            for col in columns:
                row[col] = float(values[j]) if col.endswith("ours") else np.nan
            rows.append(row)
    return rows


FIGURE_CODE = ("adaptarm.analysis.plots", "adaptarm.reports.interactive", "adaptarm.reports.render")


def run_figure(
    cache: ArtifactCache, name: str, outcome: RunOutcome, title: str, draw: Callable[[], Any],
    panels: Callable[[], list[Panel]] | None = None, code: tuple[str, ...] = (),
) -> tuple[str, str | None]:
    """A run's figure as PNG (``name``, a path relative to the cache's root) and, with ``panels``, its
    interactive twin (``<name without .png>.plotly.js``), each made only when its inputs changed.

    Parameters
    ----------
    cache : ArtifactCache
        The report's artifact cache.
    name : str
        Path of the PNG relative to the report's folder.
    outcome : RunOutcome
        The run drawn; its ``trace_sha256`` (the stored trace's content) is the figure's input.  Without
        one the figure is always made.
    title : str
        The figure's title (an input too).
    draw : callable
        Returns the matplotlib figure.
    panels : callable, optional
        Returns the panels of the interactive twin (:mod:`.interactive`).
    code : tuple of str
        Modules whose source the figure also depends on (where ``draw`` lives), besides :data:`FIGURE_CODE`.

    Returns
    -------
    (str, str or None)
        The PNG's and the interactive script's paths relative to the root.
    """
    from .render import figure_png

    inputs = {"trace": outcome.trace_sha256, "title": title, "file": name}
    def key(kind: str) -> str | None:  # no trace checksum, nothing to key on: always drawn
        return artifact_key(kind, inputs, FIGURE_CODE + code) if outcome.trace_sha256 is not None else None

    cache.file(name, "figure", key("figure-png"), lambda: figure_png(draw()))
    if panels is None or outcome.result is None:
        return name, None
    from .interactive import figure_script, traces_figure

    script = name.removesuffix(".png") + ".plotly.js"
    result = outcome.result
    cache.file(script, "interactive", key("figure-plotly"), lambda: figure_script(traces_figure(result.t, panels(), title)))
    cache.twins[name] = script
    return name, script


def plotly_asset(cache: ArtifactCache) -> str:
    """``plotly.min.js`` beside the report (written once per plotly version); its path relative to the root."""
    from .interactive import PLOTLY_JS, plotly_js

    cache.file(PLOTLY_JS, "asset", artifact_key("plotly.js", {}, ()), plotly_js)
    return PLOTLY_JS


def relative(path: Path, root: Path) -> str:
    """``path`` relative to ``root``, with forward slashes (as a report links it)."""
    return Path(path).relative_to(root).as_posix()
