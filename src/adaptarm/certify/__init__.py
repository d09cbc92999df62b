"""Certified premises of the stability argument (issue 20, first step).

- :mod:`adaptarm.certify.region`: the region a certificate covers (:class:`Region`,
  :func:`region_from_scenario`);
- :mod:`adaptarm.certify.bound`: a certified upper bound of ``sup ||X|| / ||z||`` over a region by
  ``arb`` ball arithmetic with branch and bound, beside a sampled lower bound (:func:`ratio_bound`).

Not yet here: the other premises, the gain search, and an ``adaptarm certify`` command.
"""

from .bound import CERTIFIED, SAMPLED, CertificationError, RatioBound, ratio_bound, ratio_bound_for_scenario
from .region import Region, region_from_mapping, region_from_scenario, region_table_from_toml

__all__ = [
    "CERTIFIED", "SAMPLED", "CertificationError", "RatioBound", "Region", "ratio_bound", "ratio_bound_for_scenario",
    "region_from_mapping", "region_from_scenario", "region_table_from_toml",
]
