"""Analysis of results: metrics, Lyapunov closed forms, figures."""

from .metrics import Metrics, compute_metrics

__all__ = ["Metrics", "compute_metrics"]
