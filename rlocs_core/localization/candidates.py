"""Modules II-III, per candidate: retrieval, 2D-2D matching, semantic check, 2D-3D, FM-PnP."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from rlocs_core.config.settings import SearchSettings
from rlocs_core.execution.substeps import substep
from rlocs_core.features import Features
from rlocs_core.interfaces import (
    DescriptorInput,
    GlobalDescriptor,
    Matcher,
    ObservationFilter,
    PoseSolver,
)
from rlocs_core.localization.filtering import filter_matches
from rlocs_core.localization.pnp import solve
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Candidate, Correspondences
from rlocs_core.maps.scene_map import SceneMap
from rlocs_core.retrieval.search import SearchIndex


class Retriever:
    """Module II: the map images whose global descriptors are most like the query's.

    The search index over the map's descriptors (``rlocs_core.retrieval.search``) is built on
    the first query and kept here: an index copies the vectors, so building one per query
    would dominate retrieval. Each ``Localizer`` has its own retriever, unless localizers
    of one map share one (the service's workers).
    """

    def __init__(self, scene_map: SceneMap, settings: SearchSettings,
                 descriptors: np.ndarray | None = None) -> None:
        self.map = scene_map
        self.settings = settings
        #: one row per map image: the map's global descriptors unless given (the first tier's)
        self.descriptors = scene_map.global_descriptors if descriptors is None else descriptors

    @cached_property
    def index(self) -> SearchIndex:
        # Threads sharing a localizer may ask at once: Python 3.11's cached_property builds
        # under a lock; without it (3.12 on) two would be built and one kept, which is
        # harmless, as both are the same index.
        return SearchIndex(self.descriptors, self.settings)

    def retrieve(self, descriptor: np.ndarray, k: int,
                 among: np.ndarray | None = None) -> list[Candidate]:
        """The k map images most similar to the query descriptor, best first; ties are
        broken by map order, so retrieval is reproducible. ``among``: the indices of the
        images to choose from (a position prior's), compared one by one; None: all."""
        if among is None:
            scores, indices = self.index.search(descriptor, k)
            found = zip(indices[0], scores[0], strict=True)
        else:
            similarities = self.descriptors[among] @ np.asarray(descriptor, np.float32).ravel()
            order = np.lexsort((among, -similarities))[:k]
            found = zip(among[order], similarities[order], strict=True)
        return [Candidate(self.map.images[i].name, rank, float(score))
                for rank, (i, score) in enumerate(found) if i >= 0]


def describe_query(descriptor: GlobalDescriptor, query: Query, pixels: np.ndarray) -> np.ndarray:
    """The query's global descriptor: from its local features where the plugin aggregates
    them, else from its pixels."""
    if descriptor.describes_from is DescriptorInput.FEATURES:
        return descriptor.describe_features(query.features)
    return descriptor.describe_named(query.name, pixels)


class CandidateMatcher:
    """2D-2D matches of the query with map images, turned into 2D-3D through their tracks.

    ``match_all(..., union=True)`` (the first tier's ``candidate_matching: union``) searches
    the candidates matched together once: the query against the union of their 3D points,
    each point once (``union_of_points``), and each candidate keeps the matches of the
    points it sees. A point several candidates see, as most are, is then compared once
    instead of once per candidate; a candidate's matches depend on those it was matched with
    (``match_group``).
    """

    def __init__(self, scene_map: SceneMap, matcher: Matcher, triangulated_only: bool) -> None:
        self.map = scene_map
        self.matcher = matcher
        self.triangulated_only = triangulated_only
        self._cameras = {image.name: image.camera for image in scene_map.images}

    def _target(self, name: str) -> tuple[Features, np.ndarray]:
        """The map image's keypoints to match and the 3D point of each (-1: none); made per
        candidate, so that a city-scale map's features stay on disk."""
        ids = self.map.point_ids[name]
        camera = self._cameras[name]
        # A loaded map keeps no image sizes; its cameras have them.
        features = self.map.features[name].with_image_size(camera.width, camera.height)
        if self.triangulated_only:
            keep = np.flatnonzero(ids >= 0)
            features, ids = features.subset(keep), ids[keep]
        return features, ids

    def match_all(self, query: Query, candidates: list[Candidate],
                  filters: list[ObservationFilter], union: bool = False) -> None:
        """Fill each candidate's 2D-3D correspondences (after the pose-free filters): one
        search per candidate, or with ``union`` one for all of them."""
        if union and len(candidates) > 1:
            self._match_union(query, candidates, filters)
            return
        for candidate in candidates:
            with substep(f"candidate-{candidate.rank}"):
                with substep("target"):
                    features, ids = self._target(candidate.name)
                found = self._search(query, features, ids)
                _keep(query, candidate, found, filters, self.map)
            candidate.match_group = (candidate.name,)

    def _match_union(self, query: Query, candidates: list[Candidate],
                     filters: list[ObservationFilter]) -> None:
        with substep("union"):
            with substep("target"):
                targets = [self._target(c.name) for c in candidates]
                features, ids = union_of_points(targets)
            found = self._search(query, features, ids)
        group = tuple(c.name for c in candidates)
        for candidate, (_, seen) in zip(candidates, targets, strict=True):
            mine = np.isin(found.points, seen)
            _keep(query, candidate, Correspondences(found.keypoints[mine], found.points[mine]),
                  filters, self.map)
            candidate.match_group = group

    def _search(self, query: Query, features: Features, ids: np.ndarray) -> Correspondences:
        """The matcher's matches of the query with ``features``, those with a 3D point."""
        with substep("match"):
            matches = self.matcher.match(query.features, features)
        points = ids[matches.indices[:, 1]]
        triangulated = points >= 0
        return Correspondences(matches.indices[triangulated, 0].astype(np.int64),
                               points[triangulated].astype(np.int64))


def _keep(query: Query, candidate: Candidate, found: Correspondences,
          filters: list[ObservationFilter], scene_map: SceneMap) -> None:
    """The candidate's correspondences: ``found``, after the pose-free filters."""
    with substep("filters"):
        kept = filter_matches(filters, query, found, scene_map, pose=None)
    candidate.num_matches = len(found)
    candidate.num_rejected_by_filters = len(found) - len(kept)
    candidate.correspondences = kept


def union_of_points(targets: list[tuple[Features, np.ndarray]]) -> tuple[Features, np.ndarray]:
    """The features of the 3D points the targets (features, point ids) see, each point once,
    with the descriptor of the first target that sees it: the best-retrieved view. Keypoints
    of several images are mixed, so only a matcher of descriptors alone can take them."""
    ids = np.concatenate([point_ids for _, point_ids in targets])
    points, first = np.unique(ids, return_index=True)
    parts = [features for features, _ in targets]
    part = None if parts[0].part is None else np.concatenate([f.part for f in parts])[first]
    union = Features(np.concatenate([f.keypoints for f in parts])[first],
                     np.concatenate([f.scores for f in parts])[first],
                     np.concatenate([f.descriptors for f in parts])[first],
                     parts[0].metric, parts[0].image_size, part, parts[0].part_widths)
    return union, points


def solve_candidates(candidates: list[Candidate], solver: PoseSolver, query: Query,
                     scene_map: SceneMap, min_inliers: int) -> None:
    """FM-PnP: one pose per candidate; it is verified with at least ``min_inliers``."""
    for candidate in candidates:
        with substep(f"candidate-{candidate.rank}"):
            candidate.fit = solve(solver, query, candidate.correspondences, scene_map)
        candidate.verified = candidate.num_inliers >= min_inliers
