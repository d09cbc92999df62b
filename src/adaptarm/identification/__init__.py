"""Identification from logs: least squares on the regressor (:mod:`adaptarm.identification.fit`)."""

from .fit import IdentificationResult, electrical_damping, extra_terms, identify, structural_base

__all__ = ["IdentificationResult", "electrical_damping", "extra_terms", "identify", "structural_base"]
