"""Modules II-III: retrieval, 2D-2D matching, 2D-3D through the map's tracks, PnP.

A query goes image on disk → local features → global descriptor → top-K map images →
matches with each candidate's triangulated keypoints → 2D-3D → PoseSolver.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rlocs_core.components import Components
from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.geometry import Camera, Pose
from rlocs_core.images import read_image
from rlocs_core.recipe import Recipe
from rlocs_core.registry import Registry
from rlocs_core.retrieval import top_k
from rlocs_core.scene_map import SceneMap
from rlocs_core.sessions import SessionImage

# What must agree between the map and the recipe for their features to be comparable.
_FEATURE_STAGES = ("local_feature", "global_descriptor")


@dataclass
class QueryResult:
    """The answer for one query, with what a user needs to understand it."""

    name: str
    cam_from_world: Pose | None
    retrieved: list[str] = field(default_factory=list)
    matches_per_candidate: dict[str, int] = field(default_factory=dict)
    num_correspondences: int = 0
    num_inliers: int = 0
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def localized(self) -> bool:
        return self.cam_from_world is not None

    def to_json(self) -> dict[str, Any]:
        pose = self.cam_from_world
        return {
            "name": self.name,
            "localized": self.localized,
            "qvec_wxyz": None if pose is None else pose.quaternion.tolist(),
            "tvec": None if pose is None else pose.translation.tolist(),
            "retrieved": self.retrieved,
            "matches_per_candidate": self.matches_per_candidate,
            "num_correspondences": self.num_correspondences,
            "num_inliers": self.num_inliers,
            "seconds": self.seconds,
        }


def check_map_compatible(scene_map: SceneMap, components: Components) -> None:
    """A map can only be queried with the features it was built with."""
    for stage in _FEATURE_STAGES:
        built = scene_map.manifest[stage]
        wanted = components.identities[stage]
        if (built["plugin"], built["params"]) != (wanted["plugin"], wanted["params"]):
            raise InputError(
                f"the map was built with {stage} {built['plugin']} {built['params']}, "
                f"but the recipe asks for {wanted['plugin']} {wanted['params']}; "
                "localize with the recipe that built the map (saved in its rlocs/recipe.yaml) "
                "or rebuild the map with this recipe"
            )


class Localizer:
    """Localizes query images against one map with one recipe's components."""

    def __init__(self, scene_map: SceneMap, recipe: Recipe, registry: Registry | None = None):
        self.map = scene_map
        self.settings = recipe.localization
        self.components = Components.from_recipe(recipe, registry)
        check_map_compatible(scene_map, self.components)
        self.components.global_descriptor.load_state(scene_map.global_state)
        # Per map image: the keypoints that have a 3D point, and which point each one is.
        self._candidates: dict[str, tuple[Features, np.ndarray]] = {}
        for image in scene_map.images:
            ids = scene_map.point_ids[image.name]
            features = scene_map.features[image.name]
            if self.settings.match_triangulated_only:
                keep = np.flatnonzero(ids >= 0)
                self._candidates[image.name] = (features.subset(keep), ids[keep])
            else:
                self._candidates[image.name] = (features, ids)

    def localize_file(self, image: SessionImage) -> QueryResult:
        """Localize an image on disk; ``seconds`` covers reading the file too."""
        start = time.perf_counter()
        pixels = read_image(image.path)
        read_seconds = time.perf_counter() - start
        result = self.localize(image.name, pixels, image.camera)
        result.seconds = {"read": read_seconds, **result.seconds,
                          "total": time.perf_counter() - start}
        return result

    def localize(self, name: str, pixels: np.ndarray, camera: Camera) -> QueryResult:
        """Localize an RGB uint8 image taken with ``camera``."""
        seconds: dict[str, float] = {}
        clock = time.perf_counter()

        query = self.components.local_feature.extract(pixels)
        seconds["extraction"] = time.perf_counter() - clock
        clock = time.perf_counter()

        descriptor = self.components.global_descriptor.describe(pixels)
        ranked = top_k(descriptor[None], self.map.global_descriptors, self.settings.retrieval_top_k)
        retrieved = [self.map.images[i].name for i in ranked[0]]
        seconds["retrieval"] = time.perf_counter() - clock
        clock = time.perf_counter()

        query_indices, point_indices, matches_per_candidate = [], [], {}
        for candidate in retrieved:
            features, ids = self._candidates[candidate]
            matches = self.components.matcher.match(query, features)
            triangulated = ids[matches.indices[:, 1]] >= 0
            query_indices.append(matches.indices[triangulated, 0])
            point_indices.append(ids[matches.indices[triangulated, 1]])
            matches_per_candidate[candidate] = int(np.count_nonzero(triangulated))
        # A keypoint matched to the same point through several candidates counts once.
        pairs = np.unique(
            np.stack([np.concatenate(query_indices), np.concatenate(point_indices)], axis=1),
            axis=0,
        )
        seconds["matching"] = time.perf_counter() - clock
        clock = time.perf_counter()

        estimate = self.components.pose_solver.solve(
            query.keypoints[pairs[:, 0]].astype(np.float64), self.map.points3d[pairs[:, 1]],
            camera,
        )
        seconds["pose"] = time.perf_counter() - clock
        accepted = estimate is not None and estimate.num_inliers >= self.settings.min_inliers
        return QueryResult(
            name=name,
            cam_from_world=estimate.cam_from_world if accepted else None,
            retrieved=retrieved,
            matches_per_candidate=matches_per_candidate,
            num_correspondences=len(pairs),
            num_inliers=estimate.num_inliers if estimate is not None else 0,
            seconds=seconds,
        )
