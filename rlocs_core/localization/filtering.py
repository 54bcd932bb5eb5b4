"""Running a recipe's ObservationFilters over map points or 2D-3D matches."""

from __future__ import annotations

import numpy as np

from rlocs_core.geometry import Pose
from rlocs_core.interfaces import FilterContext, ObservationFilter
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import Correspondences
from rlocs_core.maps.scene_map import SceneMap


def _attributes(scene_map: SceneMap, points: np.ndarray) -> dict[str, np.ndarray]:
    return {name: values[points] for name, values in scene_map.point_attributes.items()}


def filter_matches(
    filters: list[ObservationFilter], query: Query, matches: Correspondences,
    scene_map: SceneMap, pose: Pose | None, iteration: int = 0,
) -> Correspondences:
    """The matches every ``matches`` filter keeps; without a pose, only the filters that
    need none run (Module III's semantic check)."""
    active = [f for f in filters
              if f.applies_to == "matches" and (pose is not None or not f.needs_pose)]
    if not active or len(matches) == 0:
        return matches
    context = FilterContext(
        camera=query.camera,
        cam_from_world=pose,
        points3d=scene_map.points3d[matches.points],
        point_attributes=_attributes(scene_map, matches.points),
        keypoints=query.features.keypoints[matches.keypoints],
        query_labels=None if query.keypoint_labels is None
        else query.keypoint_labels[matches.keypoints],
        iteration=iteration,
    )
    keep = np.ones(len(matches), bool)
    for observation_filter in active:
        keep &= observation_filter.select(context)
    return matches.subset(keep)


def select_points(
    filters: list[ObservationFilter], query: Query, points: np.ndarray, scene_map: SceneMap,
    pose: Pose, iteration: int = 0,
) -> np.ndarray:
    """The map point indices among ``points`` that every ``points`` filter keeps."""
    active = [f for f in filters if f.applies_to == "points"]
    if not active or len(points) == 0:
        return points
    context = FilterContext(
        camera=query.camera, cam_from_world=pose, points3d=scene_map.points3d[points],
        point_attributes=_attributes(scene_map, points), iteration=iteration,
    )
    keep = np.ones(len(points), bool)
    for observation_filter in active:
        keep &= observation_filter.select(context)
    return points[keep]


def in_view(query: Query, pose: Pose, points3d: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
    """Mask of the points in front of the camera that project inside the image."""
    points_cam = pose.transform(points3d)
    front = points_cam[:, 2] > 1e-6
    mask = np.zeros(len(points3d), bool)
    if not front.any():
        return mask
    pixels = query.camera.project(points_cam[front])
    camera = query.camera
    inside = ((pixels[:, 0] >= -margin_px) & (pixels[:, 0] <= camera.width + margin_px)
              & (pixels[:, 1] >= -margin_px) & (pixels[:, 1] <= camera.height + margin_px))
    mask[np.flatnonzero(front)[inside]] = True
    return mask
