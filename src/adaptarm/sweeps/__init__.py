"""Sweeps: robustness maps over many runs, on all cores or a Dask cluster, resumable.

:mod:`.spec` reads and expands a TOML specification, :mod:`.execute` runs it chunk by chunk into
``runs.parquet``, :mod:`.report` writes the robustness report.
"""

from .execute import load_runs, run_sweep
from .report import write_sweep_report
from .spec import Expansion, SweepSpec, load_spec, parse_spec

__all__ = ["Expansion", "SweepSpec", "load_runs", "load_spec", "parse_spec", "run_sweep", "write_sweep_report"]
