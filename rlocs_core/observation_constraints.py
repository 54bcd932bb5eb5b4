"""Per-point observation constraints of the paper (Sec. III-C, Eqs. 4-6).

For a point X seen from camera centres C_1..C_N: the maximum visible distance
L = max_i |X - C_i|, the mean visible direction n = mean_i (C_i - X)/|C_i - X| and the
maximum visible angle θ = 2 max_i arccos(n̂ · (C_i - X)/|C_i - X|). They define the cone
from which the point can be seen.
"""

from __future__ import annotations

import numpy as np


def visibility_cones(
    points3d: np.ndarray, camera_centers: np.ndarray, point_ids: list[np.ndarray]
) -> dict[str, np.ndarray]:
    """``max_distance`` (P,), ``mean_direction`` (P,3) unit, ``max_angle_deg`` (P,),
    ``track_length`` (P,). ``point_ids[i]`` maps keypoints of image i to points (-1: none)."""
    num_points = len(points3d)
    observer_points, observer_images = [], []
    for image_index, ids in enumerate(point_ids):
        seen = ids[ids >= 0]
        observer_points.append(seen)
        observer_images.append(np.full(len(seen), image_index))
    point_of = np.concatenate(observer_points) if observer_points else np.zeros(0, np.int64)
    image_of = np.concatenate(observer_images) if observer_images else np.zeros(0, np.int64)

    rays = camera_centers[image_of] - points3d[point_of]
    lengths = np.linalg.norm(rays, axis=1)
    units = rays / np.maximum(lengths, 1e-12)[:, None]

    max_distance = np.zeros(num_points)
    np.maximum.at(max_distance, point_of, lengths)
    direction_sum = np.zeros((num_points, 3))
    np.add.at(direction_sum, point_of, units)
    track_length = np.bincount(point_of, minlength=num_points)
    mean_direction = direction_sum / np.maximum(track_length, 1)[:, None]
    # Eq. 6 takes the angle to n; n is averaged unit vectors, so normalise before arccos.
    mean_unit = mean_direction / np.maximum(np.linalg.norm(mean_direction, axis=1), 1e-12)[:, None]
    angles = np.degrees(np.arccos(np.clip(np.sum(units * mean_unit[point_of], axis=1), -1, 1)))
    max_angle = np.zeros(num_points)
    np.maximum.at(max_angle, point_of, 2.0 * angles)
    return {
        "max_distance": max_distance,
        "mean_direction": mean_unit,
        "max_angle_deg": max_angle,
        "track_length": track_length.astype(np.int64),
    }
