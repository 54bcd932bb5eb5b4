"""Modules II-IV: from a query image to its pose against a map.

One module per step: ``candidates`` (retrieval, per-candidate matching, FM-PnP),
``clustering`` (DBSCAN over candidate poses, re-ranking), ``coarse`` (the initial pose),
``refinement`` with ``knn``, ``filtering`` and ``uncertainty`` (Module IV), and
``localizer``, which runs them in order. ``records`` holds the data they exchange.
"""

from rlocs_core.localization.candidates import Retriever
from rlocs_core.localization.localizer import Localizer, check_map_compatible
from rlocs_core.localization.records import (
    Candidate,
    Correspondences,
    Failure,
    Inliers,
    QueryResult,
)

__all__ = ["Candidate", "Correspondences", "Failure", "Inliers", "Localizer", "QueryResult",
           "Retriever", "check_map_compatible"]
