"""One query through Modules II-IV, as ``Localizer.localize`` lists the stages: features
(conditioned for a dark or noisy query) → the first tier, where the recipe has one →
retrieval (Module II) → per-candidate matching and the coarse pose: pooled, or FM-PnP +
DBSCAN + re-rank (Module III) → escalation → refinement and acceptance (Module IV) → the
learned step. The stages pass one ``QueryState``; docs/architecture.md draws the path."""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from rlocs_core.config.recipe import Recipe
from rlocs_core.errors import InputError, RecipeError
from rlocs_core.execution.substeps import StageClock
from rlocs_core.execution.tasks import PluginBlueprint
from rlocs_core.features import Features
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.images import check_image_side, check_image_size, read_image
from rlocs_core.io.intrinsics import QueryIntrinsics
from rlocs_core.io.sessions import SessionImage, query_intrinsics
from rlocs_core.localization.candidates import CandidateMatcher, Retriever
from rlocs_core.localization.coarse import CoarseOutcome, verify_in_order
from rlocs_core.localization.confidence import (
    ConfidenceModel,
    load_tracked_model,
    pose_evidence,
)
from rlocs_core.localization.covariance import pose_covariance
from rlocs_core.localization.escalation import Escalation, Step
from rlocs_core.localization.prior import PositionPrior, use_prior
from rlocs_core.localization.query import Query
from rlocs_core.localization.query_state import QueryState
from rlocs_core.localization.records import Candidate, Failure, Inliers, PoseFit, QueryResult
from rlocs_core.localization.refinement import Refiner
from rlocs_core.localization.two_tier import FirstTier, FirstTierOutcome, TierMatching
from rlocs_core.maps.feature_cache import FeatureCache
from rlocs_core.maps.scene_map import SceneMap
from rlocs_core.point_attributes import SEMANTIC_LABEL
from rlocs_core.registry.components import Components
from rlocs_core.registry.discovery import Registry
from rlocs_core.segmentation.labels import sample_labels

T = TypeVar("T")


def check_map_compatible(scene_map: SceneMap, components: Components) -> None:
    """A map can only be queried with the features it was built with, and filters need
    the per-point attributes they read."""
    manifest = scene_map.manifest
    for stage, built in (("local_feature", manifest.local_feature),
                         ("global_descriptor", manifest.global_descriptor),
                         ("first_global_descriptor", manifest.first_global_descriptor)):
        wanted = components.identities.get(stage)
        if wanted is None:  # a first tier the recipe does not use
            continue
        if built is None:
            raise InputError(
                f"the recipe asks for {stage} {wanted['plugin']}, but the map was built without "
                f"one; rebuild the map with this recipe, or localize with {stage}: null")
        if (built.plugin, built.params) != (wanted["plugin"], wanted["params"]):
            raise InputError(
                f"the map was built with {stage} {built.plugin} {built.params}, "
                f"but the recipe asks for {wanted['plugin']} {wanted['params']}; "
                "localize with the recipe that built the map (saved in its rlocs/recipe.yaml) "
                "or rebuild the map with this recipe"
            )
    for index, observation_filter in enumerate(components.observation_filters):
        _check_filter(scene_map, components, f"observation_filters[{index}]", observation_filter)


def _check_filter(scene_map: SceneMap, components: Components, where: str,
                  observation_filter) -> None:
    for attribute in observation_filter.required_attributes:
        if attribute not in scene_map.point_attributes:
            hint = (" it was built without a segmenter: rebuild it with a recipe that has "
                    "`segmenter:`" if attribute == SEMANTIC_LABEL else " rebuild it")
            raise InputError(
                f"{where} ({observation_filter.name}) needs the per-point attribute "
                f"{attribute!r}, which the map does not have;{hint}"
            )
    if SEMANTIC_LABEL in observation_filter.required_attributes and components.segmenter is None:
        raise InputError(f"{where} ({observation_filter.name}) compares query labels with map "
                         "labels, but the recipe has no `segmenter:` to label the query")


def _rebuilt(plugins: T) -> T:
    """A plugin (or a list of them) built again from its blueprint; None stays None."""
    if isinstance(plugins, list):
        return [PluginBlueprint.of(plugin).build() for plugin in plugins]
    return None if plugins is None else PluginBlueprint.of(plugins).build()


class Localizer:
    """Localizes query images against one map with one recipe's components.

    ``retriever``: one shared by the localizers of one map and ``retrieval:`` section (the
    service's workers), so that they hold one retrieval index; by default the localizer's own.
    ``first_retriever``: the same for the first tier of a two-tier retrieval
    (``two_tier.first_retriever``).
    """

    def __init__(self, scene_map: SceneMap, recipe: Recipe, registry: Registry | None = None,
                 retriever: Retriever | None = None, components: Components | None = None,
                 first_retriever: Retriever | None = None):
        # A map's learned part shares its global descriptors, so one retriever serves both.
        if retriever is not None and (
                retriever.map.global_descriptors is not scene_map.global_descriptors
                or retriever.settings != recipe.retrieval):
            raise ValueError("the retriever searches another map or with other settings")
        self.map = scene_map
        self.recipe, self.registry = recipe, registry
        self.settings = recipe.localization
        self.components = components or Components.from_recipe(recipe, registry)
        check_map_compatible(scene_map, self.components)
        self.components.global_descriptor.load_state(scene_map.global_state)
        self.retriever = retriever or Retriever(scene_map, recipe.retrieval)
        first = self.components.first_global_descriptor
        self.first_tier = (None if first is None
                           else FirstTier(scene_map, recipe, first, first_retriever))
        self.candidate_matcher = CandidateMatcher(scene_map, self.components.matcher,
                                                  self.settings.match_triangulated_only)
        self.refiner = (Refiner(scene_map, self.settings.refinement,
                                self.components.observation_filters,
                                self.components.pose_solver, self.settings.min_inliers)
                        if self.settings.refinement.enabled else None)
        self.escalation = Escalation(scene_map, recipe, self.components, self.retriever,
                                     self.candidate_matcher, self.refiner, registry)
        self.confidence = ConfidenceModel.load(self.settings.confidence_model)
        self.tracked_confidence = load_tracked_model(self.settings.tracked_confidence_model)
        self.learned = self._learned_localizer(recipe, registry)
        self.feature_cache: FeatureCache | None = None

    def use_feature_cache(self, root: Path | None) -> None:
        """Read and write the query features of the recipe's local feature (and of the
        learned step's) in the feature cache under ``root`` (None: none), keyed as mapping
        features are, by the image file and the plugin: a query localized again (another
        ablation row, a re-run) is not extracted again. Conditioned queries always are."""
        self.feature_cache = None if root is None else FeatureCache.for_plugin(
            root, self.components.local_feature, self.components.identities["local_feature"])
        if self.learned is not None:
            self.learned.use_feature_cache(root)

    def replica(self) -> Localizer:
        """A localizer for another thread: the same map and retriever (read only, and the
        retriever's index is shared), every plugin built again from its blueprint, so its
        ``escalation`` and ``learned`` localizer hold plugins of their own too (they are
        built from the new components and the recipe)."""
        components = dataclasses.replace(self.components, **{
            field.name: _rebuilt(getattr(self.components, field.name))
            for field in dataclasses.fields(self.components) if field.name != "identities"})
        replica = Localizer(self.map, self.recipe, self.registry, self.retriever, components,
                            self.first_tier.retriever if self.first_tier else None)
        replica.feature_cache = self.feature_cache  # entries are written atomically
        if replica.learned is not None and self.learned is not None:
            replica.learned.feature_cache = self.learned.feature_cache
        return replica

    def _learned_localizer(self, recipe: Recipe, registry: Registry | None) -> Localizer | None:
        """The localizer of the learned step, on the map's learned part; None where the step
        is off or cannot run here (a warning says why, once)."""
        components = self.components.for_learned_step(recipe, registry)
        if components is None:
            return None
        if self.map.learned is None:
            warnings.warn("localization.escalation.learned is skipped: the map has no learned "
                          "part (it was built where the learned feature's weights were not "
                          "installed, or with the step off); rebuild it with `rlocs map` to "
                          "use the step", stacklevel=1)
            return None
        try:
            return Localizer(self.map.learned, recipe.learned_step(), registry, self.retriever,
                             components)
        except InputError as error:
            raise InputError(f"the map's learned part (localization.escalation.learned): "
                             f"{error}") from None

    def localize_file(self, image: SessionImage,
                      prior: PositionPrior | None = None) -> QueryResult:
        """Localize an image on disk; ``seconds`` covers reading the file too."""
        return from_file(image, lambda pixels, intrinsics: self.localize(
            image.name, pixels, intrinsics, image_path=image.path, prior=prior))

    def localize(self, name: str, pixels: np.ndarray, camera: Camera | QueryIntrinsics,
                 descriptor: np.ndarray | None = None,
                 image_path: Path | None = None,
                 prior: PositionPrior | None = None) -> QueryResult:
        """Localize an RGB uint8 image taken with ``camera``; an image of another size than
        the camera's is an ``InputError``: its intrinsics would not apply. ``camera`` as
        ``QueryIntrinsics`` (``rlocs_core.io.intrinsics``): a scaled camera, or a prior
        whose focal length is estimated with the pose. ``descriptor``: the query's global
        descriptor where the caller has it (the learned step reuses the first attempt's),
        else computed here. ``image_path``: the file the pixels were read from, the key of
        the feature cache (``use_feature_cache``). ``prior``: where the query was taken,
        which narrows retrieval to the map images near it (``localization.prior``)."""
        state = self._extracted(QueryState(
            name, pixels, self._intrinsics(name, pixels, camera), image_path, descriptor,
            prior=use_prior(prior, self.map, self.settings.prior)))
        # Modules II-III with the first tier's descriptor, where the recipe has one.
        first = self._first_tier(state.query, pixels, state.conditioned, state.clock)
        if first.stands:
            state.candidates, state.coarse, state.matched = (first.candidates, first.coarse,
                                                             first.query)
        else:
            if first.ran:
                state.steps.append(Step.SECOND_RETRIEVAL)
            # Module II: retrieval with the global descriptor.
            retrieved = self._retrieve(
                state.global_descriptor(self.components.global_descriptor), state.query,
                state.clock)
            # Module III: FM-PnP per candidate, clustering and re-ranking (or pooled PnP).
            state.candidates, state.coarse = self._coarse(state.query, retrieved,
                                                          first.reusable, state.clock)
            state.candidates, state.coarse, taken = self.escalation.escalate(
                state.query, state.descriptor, state.candidates, state.coarse, state.clock)
            state.steps += taken
            state.matched = state.query
        result = state.result()
        # Module IV: refinement with the observation constraints, then acceptance.
        if state.coarse.fit is not None:
            self._finish(result, state.matched, state.coarse.fit, state.clock)
        if result.cam_from_world is None and self.learned is not None:
            result = self._learned_attempt(result, state)
        result.prior = state.prior
        return result

    def track(self, name: str, pixels: np.ndarray, camera: Camera | QueryIntrinsics,
              prediction: Pose, image_path: Path | None = None,
              radius_px: float | None = None, refine: bool = False) -> QueryResult:
        """Module IV alone from ``prediction`` (a sequence's predicted pose, so no retrieval
        and no coarse stage): the guided matches of the map points in view of it and their
        pose, trusted by ``tracked_confidence_model``, which needs no Monte-Carlo spread
        (``refine``: refined and trusted as any query's pose). Without a pose where they
        hold none. ``radius_px``: the guided search's radius, else the recipe's."""
        if self.refiner is None:
            raise RecipeError("localization.sequence tracks frames with Module IV: enable "
                              "localization.refinement")
        state = self._extracted(QueryState(
            name, pixels, self._intrinsics(name, pixels, camera), image_path))
        with state.clock.stage("tracking"):
            fit = self.refiner.guided_fit(state.query, prediction, 1, radius_px)
        result = QueryResult(name, None, Failure.NO_POSE, seconds=state.clock.seconds,
                             intrinsics=state.intrinsics)
        if fit is None:
            return result
        result.failure = None
        if refine:
            self._finish(result, state.query, fit, state.clock)
            return result
        # The tracking pass's pose as it is: a pass more at the refinement's radius cost
        # 0.005-0.008 s a frame and moved the walk's medians by less than their spread.
        result.coarse_cam_from_world = fit.cam_from_world
        self._accept(result, state.query, fit, self.tracked_confidence)
        return result

    def _extracted(self, state: QueryState) -> QueryState:
        """``state`` with its local features: with the night parameters for a dark or noisy
        query (escalation's first step)."""
        state.conditioned = self.escalation.needs_conditioning(state.pixels, state.clock)
        if state.conditioned:
            state.steps.append(Step.CONDITIONED)
        state.query = self._query(state)
        return state

    def _intrinsics(self, name: str, pixels: np.ndarray,
                    camera: Camera | QueryIntrinsics) -> QueryIntrinsics:
        """The query's intrinsics, checked against the image and the pose solver."""
        intrinsics = (camera if isinstance(camera, QueryIntrinsics)
                      else QueryIntrinsics.given(camera))
        check_image_side(pixels, f"query {name}")
        check_image_size(pixels, intrinsics.camera, name)
        solver = self.components.pose_solver
        if intrinsics.estimate_focal and not solver.estimates_focal:
            raise InputError(f"the query has no intrinsics, and pose_solver {solver.name} "
                             "cannot estimate a focal length; give the query's camera, or "
                             "use pose_solver pycolmap_lo_ransac")
        return intrinsics

    def _first_tier(self, query: Query, pixels: np.ndarray, conditioned: bool,
                    clock: StageClock) -> FirstTierOutcome:
        """The first tier's outcome; a skipped one without a first tier, or for a
        conditioned query (two_tier.py says why)."""
        if self.first_tier is None or conditioned:
            return FirstTierOutcome.skipped(query)
        return self.first_tier.attempt(query, pixels, self.candidate_matcher,
                                       self.components.pose_solver,
                                       self.components.observation_filters, clock)

    def _retrieve(self, descriptor: np.ndarray, query: Query,
                  clock: StageClock) -> list[Candidate]:
        """Module II: the ``retrieval_top_k`` nearest mapping images (of those near the
        query's prior, where it has one)."""
        with clock.stage("retrieval"):
            return self.retriever.retrieve(descriptor, self.settings.retrieval_top_k,
                                           query.near_images)

    def _coarse(self, query: Query, candidates: list[Candidate], reused: list[Candidate],
                clock: StageClock) -> tuple[list[Candidate], CoarseOutcome]:
        """Module III over the retrieved candidates: their 2D-3D matches (those of
        ``reused``, the first tier's, are reused) and the coarse stage."""
        matching = TierMatching(self.candidate_matcher, query,
                                self.components.observation_filters, reused=reused)
        return verify_in_order(query, candidates, self.settings.coarse,
                               self.components.pose_solver, self.map, matching, clock)

    def _learned_attempt(self, first: QueryResult, state: QueryState) -> QueryResult:
        """The learned step: the query localized again on the map's learned part, with its
        global descriptor; its result where it gives a pose (or holds one back for
        ``low_confidence``), else the first attempt's. Either way ``escalation`` records the
        step and ``seconds["learned"]`` its whole cost."""
        descriptor = state.global_descriptor(self.components.global_descriptor)
        clock = time.perf_counter()
        prior = None if state.prior is None else state.prior.prior
        second = self.learned.localize(first.name, state.pixels, state.intrinsics, descriptor,
                                       state.image_path, prior)
        seconds = {**first.seconds, Step.LEARNED: time.perf_counter() - clock}
        steps = [*first.escalation, Step.LEARNED]
        # A pose the step found but held back (low_confidence) is kept for inspection.
        if second.cam_from_world is None and second.rejected_pose is None:
            first.seconds, first.escalation = seconds, steps
            return first
        second.seconds, second.escalation = seconds, [*steps, *second.escalation]
        return second

    def _query(self, state: QueryState) -> Query:
        """The query's features (timed as ``extraction``) and, with a segmenter, the labels at
        its keypoints (as ``segmentation``, and only there)."""
        with state.clock.stage("extraction"):
            features = self._extract(state.pixels, state.conditioned, state.image_path)
        labels = None
        segmenter = self.components.segmenter
        if segmenter is not None:
            with state.clock.stage("segmentation"):
                labels = sample_labels(segmenter.segment_named(state.name, state.pixels),
                                       features.keypoints)
        near = None if state.prior is None else state.prior.images_within
        return Query(state.name, features, state.intrinsics.camera, labels,
                     state.intrinsics.estimate_focal, near)

    def _extract(self, pixels: np.ndarray, conditioned: bool,
                 image_path: Path | None) -> Features:
        """The features of the pixels: from the feature cache where it holds the file's
        (the recipe's own feature only: a conditioned query is always extracted), else
        extracted (and stored there)."""
        cache = None if image_path is None or conditioned else self.feature_cache
        features = None if cache is None else cache.load(image_path)
        if features is None:
            features = self.escalation.feature(conditioned).extract(pixels)
            if cache is not None:
                cache.store(image_path, features)
        return features.with_image_size(pixels.shape[1], pixels.shape[0])

    def _finish(self, result: QueryResult, query: Query, fit: PoseFit,
                clock: StageClock) -> None:
        """Refine the coarse pose if the recipe says so, then accept it or say why not."""
        result.coarse_cam_from_world = fit.cam_from_world
        if self.refiner is not None and fit.num_inliers >= self.settings.min_inliers:
            with clock.stage("refinement"):
                outcome = self.refiner.refine(query, fit)
            fit = outcome.fit
            result.refinement = outcome.iterations
            result.coarse_uncertainty = outcome.start_uncertainty
            result.uncertainty = outcome.uncertainty
        self._accept(result, query, fit, self.confidence)

    def _accept(self, result: QueryResult, query: Query, fit: PoseFit,
                model: ConfidenceModel) -> None:
        """Return ``fit``'s pose in ``result`` where it has ``min_inliers`` and its
        confidence by ``model`` clears ``min_confidence``; else say why not."""
        result.estimated_camera = fit.camera
        result.num_correspondences = len(fit.correspondences)
        result.num_inliers = fit.num_inliers
        if fit.num_inliers < self.settings.min_inliers:
            result.failure = Failure.TOO_FEW_INLIERS
            return
        inliers = fit.inliers
        result.inliers = Inliers(query.points2d(inliers.keypoints), inliers.points)
        result.covariance = pose_covariance(fit.cam_from_world, result.inliers.pixels,
                                            self.map.points3d[inliers.points],
                                            fit.camera or query.camera)
        result.confidence = model.of(pose_evidence(
            fit.num_inliers, len(fit.correspondences), result.uncertainty, result.covariance))
        if _held_back(result.confidence, self.settings.min_confidence):
            result.failure, result.rejected_pose = Failure.LOW_CONFIDENCE, fit.cam_from_world
        else:
            result.cam_from_world = fit.cam_from_world


def from_file(image: SessionImage,
              localize: Callable[[np.ndarray, QueryIntrinsics], QueryResult]) -> QueryResult:
    """``localize(pixels, intrinsics)`` of an image on disk, its ``seconds`` covering the
    reading of the file too (``read``) and the whole (``total``)."""
    start, clock = time.perf_counter(), StageClock()
    with clock.stage("read"):
        pixels = read_image(image.path)
        intrinsics = query_intrinsics(image, pixels)  # the messages name the file
    result = localize(pixels, intrinsics)
    result.seconds = {**clock.seconds, **result.seconds, "total": time.perf_counter() - start}
    return result


def _held_back(confidence: float | None, minimum: float | None) -> bool:
    """Whether a pose of ``confidence`` falls below ``localization.min_confidence``; one
    without a confidence (Module IV off) is never held back, as the setting documents."""
    return minimum is not None and confidence is not None and confidence < minimum
