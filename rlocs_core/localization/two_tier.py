"""Two-tier retrieval: the recipe's ``first_global_descriptor`` first.

A query is first retrieved with a cheaper descriptor, typically one aggregated from the
local features it already has (``vlad``); its pose stands only where the winning cluster
holds ``min_agreeing_candidates`` verified candidates, i.e. where independent candidate poses
agree. Every other query is described by the recipe's ``global_descriptor`` (DenseVLAD: a
second, dense pass over its pixels) and retrieved again, and from there goes the path it
would have gone without the first tier (the first tier's matches are reused, not recomputed).
A query the conditioning step flags as dark or noisy skips the first tier: under night and
relighting the detector's keypoints are not those of the mapping images, so their VLAD
finds the wrong images (docs/benchmarks.md, "Retrieval from the local features").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rlocs_core.config.recipe import Recipe
from rlocs_core.config.settings import LocalizationSettings
from rlocs_core.execution.substeps import StageClock
from rlocs_core.interfaces import GlobalDescriptor, ObservationFilter, PoseSolver
from rlocs_core.localization.candidates import CandidateMatcher, Retriever, describe_query
from rlocs_core.localization.coarse import CoarseOutcome, verify_in_order
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Candidate
from rlocs_core.maps.scene_map import SceneMap


@dataclass(frozen=True, eq=False)
class TierMatching:
    """The coarse stage's matching of one tier (``coarse.BatchMatching``): ``query`` with
    each candidate of a batch (``union``: one search of their points), after the pose-free
    ``filters``; candidates of ``reused`` matched alone keep their matches (``reuse_matches``)."""

    matcher: CandidateMatcher
    query: Query
    filters: list[ObservationFilter]
    union: bool = False
    reused: list[Candidate] = field(default_factory=list)

    def match(self, batch: list[Candidate]) -> None:
        self.matcher.match_all(self.query, reuse_matches(batch, self.reused), self.filters,
                               self.union)


@dataclass(eq=False)
class FirstTierOutcome:
    """What the first tier leaves a query: its candidates and coarse outcome, the query they
    were matched with (its strongest keypoints), whether the pose ``stands``, and the
    candidates whose matches the second tier may reuse (``reusable``: those matched with
    all the query's keypoints). ``ran``: False where the first tier did not run at all."""

    candidates: list[Candidate]
    coarse: CoarseOutcome | None
    query: Query
    stands: bool
    reusable: list[Candidate]
    ran: bool = True

    @classmethod
    def skipped(cls, query: Query) -> FirstTierOutcome:
        """The outcome where the first tier does not run: nothing stands, nothing to reuse."""
        return cls([], None, query, False, [], ran=False)


class FirstTier:
    """The first retrieval of one map and recipe, and whether its pose stands."""

    def __init__(self, scene_map: SceneMap, recipe: Recipe, descriptor: GlobalDescriptor,
                 retriever: Retriever | None = None) -> None:
        self.map = scene_map
        self.descriptor = descriptor
        self.settings = recipe.localization
        descriptor.load_state(scene_map.first_global_state)
        #: over the map's first-tier descriptors; ``first_retriever`` shares one between threads
        self.retriever = retriever or first_retriever(scene_map, recipe)

    def attempt(self, query: Query, pixels: np.ndarray, matcher: CandidateMatcher,
                solver: PoseSolver, filters: list[ObservationFilter],
                clock: StageClock) -> FirstTierOutcome:
        """The first tier's candidates, matched with the query's
        ``first_tier.max_query_keypoints`` strongest keypoints, and their coarse outcome (in
        retrieval order and stopping early where ``coarse.early_stop`` says so, as the second
        tier). Retrieval describes the query with all its keypoints."""
        with clock.stage("retrieval"):
            candidates = self.retriever.retrieve(describe_query(self.descriptor, query, pixels),
                                                 self.settings.retrieval_top_k,
                                                 query.near_images)
        union = self.settings.first_tier.candidate_matching == "union"
        strongest = query.strongest(self.settings.first_tier.max_query_keypoints)
        candidates, coarse = verify_in_order(
            strongest, candidates, self.settings.coarse, solver, self.map,
            TierMatching(matcher, strongest, filters, union), clock)
        # Matches of the strongest keypoints alone are not those of all of them.
        all_keypoints = len(strongest.features) == len(query.features)
        return FirstTierOutcome(candidates, coarse, strongest, self.stands(coarse, candidates),
                                candidates if all_keypoints else [])

    def stands(self, coarse: CoarseOutcome, candidates: list[Candidate]) -> bool:
        """``pose_stands`` under this recipe's settings."""
        return pose_stands(coarse, candidates, self.settings)


def pose_stands(coarse: CoarseOutcome, candidates: list[Candidate],
                settings: LocalizationSettings) -> bool:
    """Whether the first tier's pose is kept: a pose with ``min_inliers`` inliers (one with
    fewer would be refused, where the second tier may still find one), from a cluster of
    ``first_tier.min_agreeing_candidates`` verified candidates or more."""
    return (coarse.fit is not None and coarse.fit.num_inliers >= settings.min_inliers
            and agreeing_candidates(coarse, candidates)
            >= settings.first_tier.min_agreeing_candidates)


def agreeing_candidates(coarse: CoarseOutcome, candidates: list[Candidate]) -> int:
    """The verified candidates in the winning cluster (none with the ``pooled`` coarse
    stage, which has no clusters)."""
    if coarse.winning_cluster is None:
        return 0
    return sum(c.verified and c.cluster == coarse.winning_cluster for c in candidates)


def first_retriever(scene_map: SceneMap, recipe: Recipe) -> Retriever:
    """A retriever over the map's first-tier descriptors, for localizers to share."""
    return Retriever(scene_map, recipe.retrieval, scene_map.first_global_descriptors)


def reuse_matches(candidates: list[Candidate], matched: list[Candidate]) -> list[Candidate]:
    """Copy the 2D-3D matches of ``matched`` into the candidates of the same image where
    they were matched alone, as the second tier matches (``match_group``): matches from a
    union search depend on the other candidates and its ratio test, so they are not reused.
    The candidates left unmatched are returned."""
    held = {c.name: c for c in matched}
    unmatched = []
    for candidate in candidates:
        earlier = held.get(candidate.name)
        if earlier is None or earlier.match_group != (candidate.name,):
            unmatched.append(candidate)
            continue
        candidate.num_matches = earlier.num_matches
        candidate.num_rejected_by_filters = earlier.num_rejected_by_filters
        candidate.correspondences = earlier.correspondences
        candidate.match_group = earlier.match_group
    return unmatched
