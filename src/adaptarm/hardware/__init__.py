"""Running the controllers on an arm: backends (``sim`` today), the supervised real-time runner and
its log.  ``adaptarm hw run CONFIG --backend sim`` and ``adaptarm hw check CONFIG``."""

from .backends import Backend, BackendError, Reading, SimBackend, WatchdogExpired
from .config import HwConfig, load_config, parse_config
from .log import load_log
from .runner import EmulatorLateWarning, RunOutcome, build_setup, preflight, run

__all__ = ["Backend", "BackendError", "EmulatorLateWarning", "HwConfig", "Reading", "RunOutcome", "SimBackend",
           "WatchdogExpired", "build_setup", "load_config", "load_log", "parse_config", "preflight", "run"]
