"""Module I: a map from a mapping session with known poses.

features → image pairs → matches → epipolar check with the known poses → triangulation →
observation constraints → map directory (written atomically).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlocs_core import __version__
from rlocs_core.cache import FeatureCache
from rlocs_core.components import Components
from rlocs_core.errors import InputError
from rlocs_core.executor import Executor
from rlocs_core.extraction import extract_features
from rlocs_core.images import read_image
from rlocs_core.observation_constraints import visibility_cones
from rlocs_core.outputs import atomic_directory
from rlocs_core.recipe import Recipe, recipe_snapshot, snapshot_to_yaml
from rlocs_core.registry import Registry, default_registry
from rlocs_core.retrieval import pose_proximity_pairs, retrieval_pairs
from rlocs_core.scene_map import MapImage, SceneMap
from rlocs_core.sessions import IMAGES_DIR, Session, read_session
from rlocs_core.triangulation import TriangulationInput, triangulate
from rlocs_core.two_view import epipolar_inliers


@dataclass(frozen=True)
class MappingReport:
    num_images: int
    num_pairs: int
    num_points: int
    mean_track_length: float
    seconds: dict[str, float]


def build_map(
    recipe: Recipe, mapping_dir: Path, out_dir: Path, cache_root: Path | None,
    registry: Registry | None = None, show_progress: bool = True,
) -> tuple[SceneMap, MappingReport]:
    """Build the map of ``mapping_dir`` and write it to ``out_dir`` (replaced when complete)."""
    registry = registry or default_registry()
    session = read_session(Path(mapping_dir), require_poses=True)
    components = Components.from_recipe(recipe, registry)
    executor = Executor(recipe.execution.workers, show_progress)
    seconds: dict[str, float] = {}

    start = time.perf_counter()
    cache = FeatureCache(cache_root, components.identities["local_feature"])
    features = extract_features(session.images, components.local_feature, cache, executor,
                                "mapping features")
    seconds["extraction"] = time.perf_counter() - start

    start = time.perf_counter()
    descriptor = components.global_descriptor
    if descriptor.requires_fit:
        descriptor.fit(_images_of(session))
    global_descriptors = np.stack(list(executor.map(
        lambda image: descriptor.describe_named(image.name, read_image(image.path)),
        session.images, "global descriptors",
    ))).astype(np.float32)
    seconds["global_descriptors"] = time.perf_counter() - start

    start = time.perf_counter()
    names = [image.name for image in session.images]
    pairs_config = recipe.mapping.pairs
    if pairs_config.method == "retrieval":
        index_pairs = retrieval_pairs(global_descriptors, pairs_config.top_k)
    else:
        index_pairs = pose_proximity_pairs([session.poses[n] for n in names], pairs_config.top_k)

    def verified_matches(pair: tuple[int, int]):
        first, second = session.images[pair[0]], session.images[pair[1]]
        matches = components.matcher.match(features[first.name], features[second.name])
        return epipolar_inliers(
            features[first.name].keypoints, first.camera, session.poses[first.name],
            features[second.name].keypoints, second.camera, session.poses[second.name],
            matches, recipe.mapping.max_epipolar_error_px,
        )

    verified = dict(zip(
        ((names[i], names[j]) for i, j in index_pairs),
        executor.map(verified_matches, index_pairs, "mapping pairs"), strict=True,
    ))
    seconds["matching"] = time.perf_counter() - start

    start = time.perf_counter()
    points = triangulate(
        TriangulationInput(
            names=names,
            cameras=[image.camera for image in session.images],
            poses=[session.poses[name] for name in names],
            features=features,
            verified=verified,
            image_dir=session.root / IMAGES_DIR,
        ),
        recipe.mapping.max_reprojection_error_px,
        recipe.mapping.min_triangulation_angle_deg,
    )
    if len(points.points3d) == 0:
        raise InputError(
            f"mapping {session.root}: no 3D point could be triangulated from "
            f"{sum(len(m) for m in verified.values())} verified matches; check that the images "
            "overlap and that trajectories.txt holds world-to-camera poses in metres"
        )
    centers = np.stack([session.poses[name].center for name in names])
    attributes = visibility_cones(points.points3d, centers, [points.point_ids[n] for n in names])
    attributes["reprojection_error_px"] = points.errors
    seconds["triangulation"] = time.perf_counter() - start

    snapshot = recipe_snapshot(recipe, registry)
    scene_map = SceneMap(
        images=[MapImage(i.name, i.key, i.camera, session.poses[i.name]) for i in session.images],
        features=features,
        global_descriptors=global_descriptors,
        points3d=points.points3d,
        colors=points.colors,
        point_ids=points.point_ids,
        point_attributes=attributes,
        global_state=descriptor.state(),
        manifest={
            "rlocs_version": __version__,
            "recipe": recipe.name,
            "mapping_session": str(session.root.resolve()),
            "num_images": len(names),
            "num_points": len(points.points3d),
            **components.identities,
        },
        recipe_yaml=snapshot_to_yaml(snapshot),
    )
    with atomic_directory(Path(out_dir)) as staging:
        scene_map.save(staging)
    track = attributes["track_length"]
    report = MappingReport(
        num_images=len(names),
        num_pairs=len(index_pairs),
        num_points=len(points.points3d),
        mean_track_length=float(track.mean()) if len(track) else 0.0,
        seconds=seconds,
    )
    return scene_map, report


def _images_of(session: Session) -> Iterator[np.ndarray]:
    for image in session.images:
        yield read_image(image.path)
