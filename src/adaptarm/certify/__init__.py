"""Certified premises of the stability argument (issue 20).

- :mod:`adaptarm.certify.region`: the region a certificate covers (:class:`Region`,
  :func:`region_from_scenario`);
- :mod:`adaptarm.certify.bound`: a certified upper bound of ``sup ||X|| / ||z||`` over a region by
  ``arb`` ball arithmetic with branch and bound, beside a sampled lower bound (:func:`ratio_bound`);
- :mod:`adaptarm.certify.premises`: the other premises, each a :class:`Premise` with its bound, margin
  and status: (3.29), (3.37), the effectiveness bounds, positive definiteness of V (``lmin(M)`` over
  the region), a discrete-time margin at the controller's rate, and the decrease condition;
- :mod:`adaptarm.certify.certificate`: :func:`certify` and :class:`Certificate` (``certificate.json``);
- :mod:`adaptarm.certify.check`: a run checked against a certificate (``adaptarm verify --certificate``);
- :mod:`adaptarm.certify.search`: the gain search (:func:`search_gains`, ``adaptarm certify --search``):
  the best cost subject to the certified premises beside the best cost without them.

Not yet here: interval forms of X and M for arms other than the two-link arm (they get sampled figures,
labelled so, and the search finds no certified gains for them).
"""

from .bound import CERTIFIED, SAMPLED, CertificationError, RatioBound, ratio_bound, ratio_bound_for_scenario
from .certificate import Certificate, certify, load_certificate
from .premises import Premise
from .region import Region, region_from_mapping, region_from_scenario, region_table_from_toml
from .search import Candidate, SearchResult, search_gains

__all__ = [
    "CERTIFIED", "SAMPLED", "Candidate", "Certificate", "CertificationError", "Premise", "RatioBound", "Region",
    "SearchResult", "certify", "load_certificate", "ratio_bound", "ratio_bound_for_scenario", "region_from_mapping",
    "region_from_scenario", "region_table_from_toml", "search_gains",
]
