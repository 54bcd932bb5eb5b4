"""Escalation: more work for a query that needs it, from cheap to dear.

A query whose statistics say it is dark or noisy is extracted with the recipe's night
parameters (``conditioned``); when the first candidates give no verified pose, more are
retrieved and the coarse stage re-runs over all of them (``more_candidates``); when there is
still no pose, the best candidate's weak pose is grown by Module IV's guided 2D-3D matching
and kept only if it converges with enough inliers and a small Monte-Carlo spread (``grown``).
The last step, a second attempt with a learned local feature on the map's learned part
(``learned``), is the ``Localizer``'s: it is a whole localization of its own.
A query no trigger fires on takes the plain path, at its plain cost. Each step a query took is
recorded, in order, in ``QueryResult.escalation``. Triggers and thresholds: docs/night.md.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from rlocs_core.config.recipe import COMPONENT_KINDS, Recipe
from rlocs_core.config.settings import EscalationSettings, LocalizationSettings
from rlocs_core.errors import InputError, PluginError
from rlocs_core.execution.substeps import StageClock
from rlocs_core.interfaces import LocalFeature
from rlocs_core.localization.candidates import CandidateMatcher, Retriever
from rlocs_core.localization.clustering import pose_distances
from rlocs_core.localization.coarse import CoarseOutcome, coarse_pose
from rlocs_core.localization.conditioning import needs_conditioning, query_statistics
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Candidate, Failure, PoseFit
from rlocs_core.localization.refinement import Refiner
from rlocs_core.maps.scene_map import SceneMap
from rlocs_core.registry.components import Components
from rlocs_core.registry.discovery import Registry, default_registry


class Step(StrEnum):
    """An escalation step a query took, in the order they come, as ``queries.json`` names it
    (``QueryResult.escalation``); a step's stage seconds are under the same name."""

    CONDITIONED = "conditioned"
    # The two-tier retrieval's second retrieval (localization/two_tier.py).
    SECOND_RETRIEVAL = "second_retrieval"
    MORE_CANDIDATES = "more_candidates"
    GROWN = "grown"
    # The Localizer's own: the query again, on the map's learned part; a "grown" after it
    # is the learned attempt's.
    LEARNED = "learned"


# The coarse failures that mean "no candidate gave a pose": more candidates may.
_NO_CANDIDATE_POSE = (Failure.NO_MATCHES, Failure.NO_CANDIDATE_POSE, Failure.ALL_CANDIDATES_NOISE)


def conditioned_feature(recipe: Recipe, registry: Registry | None = None) -> LocalFeature | None:
    """The local feature a conditioned query is extracted with (None: conditioning off, or
    no conditioning params for the recipe's local feature).

    Its descriptors are compared with the map's, so it is the recipe's own plugin, its params
    the recipe's with that plugin's entry of the conditioning ``params`` laid over them.
    """
    escalation = recipe.localization.escalation
    settings = escalation.conditioning
    if not (escalation.enabled and settings.enabled):
        return None
    registry = registry or default_registry()
    kind = COMPONENT_KINDS["local_feature"]
    for plugin in settings.params:
        try:
            registry.get(kind, plugin)
        except PluginError as error:
            raise InputError(f"localization.escalation.conditioning.params.{plugin}: {error}; "
                             "key each entry by the local feature plugin it conditions") from None
    feature = recipe.local_feature
    if feature.plugin not in settings.params:
        return None
    return registry.create(kind, feature.plugin,
                           {**feature.params, **settings.params[feature.plugin]},
                           f"localization.escalation.conditioning.params.{feature.plugin}")


class Escalation:
    """The escalation steps of one recipe on one map; its plugins are built once."""

    def __init__(self, scene_map: SceneMap, recipe: Recipe, components: Components,
                 retriever: Retriever, candidate_matcher: CandidateMatcher,
                 refiner: Refiner | None, registry: Registry | None = None) -> None:
        self.map = scene_map
        self.localization: LocalizationSettings = recipe.localization
        self.settings: EscalationSettings = recipe.localization.escalation
        self.retriever = retriever
        self.components = components
        self.candidate_matcher = candidate_matcher
        self.conditioned = conditioned_feature(recipe, registry)
        grow = self.settings.enabled and self.settings.grow.enabled
        self.refiner = refiner if refiner is not None or not grow else Refiner(
            scene_map, self.localization.refinement, components.observation_filters,
            components.pose_solver, self.localization.min_inliers)

    def needs_conditioning(self, pixels: np.ndarray, clock: StageClock) -> bool:
        """Whether the query is extracted with the conditioned feature: it is dark or noisy,
        and the recipe conditions its local feature (the statistics timed as
        ``conditioning``)."""
        if self.conditioned is None:
            return False
        with clock.stage("conditioning"):
            statistics = query_statistics(pixels)
        return needs_conditioning(statistics, self.settings.conditioning)

    def feature(self, conditioned: bool) -> LocalFeature:
        """The local feature a query is extracted with: the conditioned one, or the recipe's."""
        return self.conditioned if conditioned else self.components.local_feature

    def escalate(self, query: Query, descriptor: np.ndarray, candidates: list[Candidate],
                 coarse: CoarseOutcome, clock: StageClock
                 ) -> tuple[list[Candidate], CoarseOutcome, list[Step]]:
        """More candidates, then a grown pose, for a query whose coarse stage gave none (one
        with a pose is returned as it is): the candidates, the coarse outcome and the steps
        taken."""
        more = self.settings.more_candidates
        if not self.settings.enabled or coarse.fit is not None:
            return candidates, coarse, []
        steps: list[Step] = []
        if (more.enabled and coarse.failure in _NO_CANDIDATE_POSE
                and len(candidates) < min(more.top_k, len(self.map.images))):
            steps.append(Step.MORE_CANDIDATES)
            with clock.stage(Step.MORE_CANDIDATES):
                candidates = self._more(query, descriptor, candidates)
                coarse = coarse_pose(query, candidates, self.localization.coarse,
                                     self.components.pose_solver, self.map)
        if coarse.fit is None and self.settings.grow.enabled:
            with clock.stage(Step.GROWN):
                grown = self._grow(query, candidates)
            if isinstance(grown, PoseFit):
                steps.append(Step.GROWN)
                coarse = CoarseOutcome(grown, None, None, coarse.reranked)
            elif grown is not None:
                coarse = CoarseOutcome(None, grown, coarse.winning_cluster, coarse.reranked)
        return candidates, coarse, steps

    def _more(self, query: Query, descriptor: np.ndarray,
              candidates: list[Candidate]) -> list[Candidate]:
        """The first ``top_k`` candidates: those held, then the new ones, matched now."""
        held = {c.name for c in candidates}
        found = self.retriever.retrieve(descriptor, self.settings.more_candidates.top_k,
                                        query.near_images)
        new = [c for c in found if c.name not in held]
        self.candidate_matcher.match_all(query, new, self.components.observation_filters)
        return candidates + new

    def _grow(self, query: Query, candidates: list[Candidate]) -> PoseFit | Failure | None:
        """The best seed's pose grown by guided matching, kept only where it converges with
        ``min_inliers`` inliers and a spread within the thresholds, and where no other seed
        (up to ``rival_seeds`` of them) converges elsewhere with ``min_inliers`` and at least
        ``rival_ratio`` of its inliers. A grown pose stays near its seed (the growth gathers
        inliers around it, it does not correct it), so two seeds that converge apart say
        the query is ambiguous: ``Failure.AMBIGUOUS``. None: no pose grown."""
        settings = self.settings.grow
        seeds = sorted((c for c in candidates if c.num_inliers >= settings.min_seed_inliers),
                       key=lambda c: -c.num_inliers)
        if not seeds:
            return None
        grown = self._converged(query, seeds[0].fit)
        if grown is None or not self._tight(query, grown):
            return None
        for rival in seeds[1:1 + settings.rival_seeds]:
            other = self._converged(query, rival.fit)
            if (other is not None and other.num_inliers >= settings.rival_ratio * grown.num_inliers
                    and self._apart(grown, other)):
                return Failure.AMBIGUOUS
        return grown

    def _converged(self, query: Query, fit: PoseFit) -> PoseFit | None:
        """Guided matching from ``fit`` while its inliers grow: the pose where it stops, if it
        has ``min_inliers`` inliers."""
        for index in range(1, self.settings.grow.max_iterations + 1):
            grown = self.refiner.guided_fit(query.with_camera(fit.camera), fit.cam_from_world,
                                            index)
            if grown is None or grown.num_inliers <= fit.num_inliers:
                break
            fit = grown
        return fit if fit.num_inliers >= self.localization.min_inliers else None

    def _tight(self, query: Query, fit: PoseFit) -> bool:
        """Whether the pose's Monte-Carlo spread is within the step's thresholds."""
        settings, spread = self.settings.grow, self.refiner.uncertainty(query, fit)
        return (spread.position_m <= settings.max_position_m
                and spread.rotation_deg <= settings.max_rotation_deg)

    def _apart(self, first: PoseFit, second: PoseFit) -> bool:
        """Whether two poses are further apart than the coarse stage's clustering joins."""
        clustering = self.localization.coarse.clustering
        distance = pose_distances([first.cam_from_world, second.cam_from_world],
                                  clustering.position_scale_m, clustering.rotation_scale_deg)
        return bool(distance[0, 1] > clustering.eps)
