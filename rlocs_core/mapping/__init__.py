"""Module I: a map from a mapping session with known poses.

``build`` runs the steps in order: ``extraction`` (cached by ``cache``) → image pairs
(``rlocs_core.retrieval.pairs``) → matches checked by ``two_view`` against the known epipolar
geometry → ``triangulation`` → ``observation_constraints`` (the per-point attributes).
"""

from rlocs_core.mapping.build import MappingReport, build_map

__all__ = ["MappingReport", "build_map"]
