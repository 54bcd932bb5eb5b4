"""The initial pose from the retrieved candidates: pooled PnP, or FM-PnP per candidate,
clustering, re-ranking and a final PnP over the winning cluster (Modules II-III)."""

from __future__ import annotations

from dataclasses import dataclass, field

from rlocs_core.config.settings import CoarseSettings
from rlocs_core.execution.substeps import substep
from rlocs_core.interfaces import PoseSolver
from rlocs_core.localization.candidates import solve, solve_candidates
from rlocs_core.localization.clustering import cluster_candidates, rerank
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Candidate, Correspondences, Failure, PoseFit
from rlocs_core.maps.scene_map import SceneMap


@dataclass(eq=False)
class CoarseOutcome:
    fit: PoseFit | None
    failure: Failure | None = None
    winning_cluster: int | None = None
    reranked: list[str] = field(default_factory=list)


def coarse_pose(query: Query, candidates: list[Candidate], settings: CoarseSettings,
                solver: PoseSolver, scene_map: SceneMap) -> CoarseOutcome:
    """The coarse stage the recipe asks for; ``failure`` names why there is no pose."""
    if not any(len(c.correspondences) for c in candidates):
        return CoarseOutcome(None, Failure.NO_MATCHES)
    if settings.pose == "pooled":
        pooled = Correspondences.pooled([c.correspondences for c in candidates])
        fit = solve(solver, query, pooled, scene_map)
        return CoarseOutcome(fit, None if fit else Failure.NO_POSE)
    solve_candidates(candidates, solver, query, scene_map, settings.min_candidate_inliers)
    with substep("clustering"):
        winner = cluster_candidates(candidates, settings.clustering)
        reranked = [c.name for c in rerank(candidates)] if settings.rerank else []
    if not any(c.verified for c in candidates):
        return CoarseOutcome(None, Failure.NO_CANDIDATE_POSE, reranked=reranked)
    if winner is None:
        return CoarseOutcome(None, Failure.ALL_CANDIDATES_NOISE, reranked=reranked)
    members = [c for c in candidates if c.cluster == winner]
    if len(members) == 1:
        fit = members[0].fit  # the final PnP would repeat the candidate's own
    else:
        fit = solve(solver, query, Correspondences.pooled([c.correspondences for c in members]),
                    scene_map)
    return CoarseOutcome(fit, None if fit else Failure.NO_POSE, winner, reranked)
