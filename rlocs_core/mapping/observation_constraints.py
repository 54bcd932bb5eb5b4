"""Per-point observation constraints of the paper (Sec. III-C, Eqs. 4-6) and the other
attributes a map stores per point (docs/data-formats.md).

For a point X seen from camera centres C_1..C_N: the maximum visible distance
L = max_i |X - C_i| (Eq. 4), the mean visible direction n = mean_i (C_i - X)/|C_i - X|
(Eq. 5, stored normalised) and the cone aperture θ = 2 max_i arccos(n̂ · (C_i - X)/|C_i - X|)
(Eq. 6). They define the cone from which the point can be seen. The semantic label is the
majority vote of the track's 2D observations; the descriptor is the track's medoid.

Every function takes the track elements of all points at once (``Tracks``, image-major) and
works with numpy group operations, so a map of tens of thousands of points costs
milliseconds.
"""

from __future__ import annotations

import numpy as np

from rlocs_core.maps.scene_map import Tracks
from rlocs_core.point_attributes import (
    CONE_APERTURE_DEG,
    DESCRIPTOR_SOURCE,
    IGNORE_LABEL,
    MAX_DISTANCE,
    MEAN_DIRECTION,
    REPROJECTION_ERROR_PX,
    SEMANTIC_LABEL,
    SEMANTIC_VOTE_SHARE,
    TRACK_LENGTH,
)

# Bounds the (points, track, D) blocks of the medoid search to about 64 MB of float64.
_MEDOID_BLOCK_ELEMENTS = 1 << 16


def visibility_cones(
    points3d: np.ndarray, camera_centers: np.ndarray, tracks: Tracks
) -> dict[str, np.ndarray]:
    """L, n (unit), θ in degrees and the track length of every point (Eqs. 4-6).

    ``camera_centers[i]`` is the centre of image i of ``tracks``.
    """
    num_points = len(points3d)
    rays = camera_centers[tracks.image] - points3d[tracks.point]
    lengths = np.linalg.norm(rays, axis=1)
    units = rays / np.maximum(lengths, 1e-12)[:, None]

    max_distance = np.zeros(num_points)
    np.maximum.at(max_distance, tracks.point, lengths)
    direction_sum = np.zeros((num_points, 3))
    np.add.at(direction_sum, tracks.point, units)
    track_length = np.bincount(tracks.point, minlength=num_points)
    # Eq. 6 takes the angle to n; n is averaged unit vectors, so normalise before arccos.
    norms = np.linalg.norm(direction_sum, axis=1)
    mean_unit = direction_sum / np.maximum(norms, 1e-12)[:, None]
    cosines = np.clip(np.sum(units * mean_unit[tracks.point], axis=1), -1.0, 1.0)
    aperture = np.zeros(num_points)
    np.maximum.at(aperture, tracks.point, 2.0 * np.degrees(np.arccos(cosines)))
    return {
        MAX_DISTANCE: max_distance,
        MEAN_DIRECTION: mean_unit,
        CONE_APERTURE_DEG: aperture,
        TRACK_LENGTH: track_length.astype(np.int64),
    }


def semantic_votes(
    labels: np.ndarray, point: np.ndarray, num_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Majority label per point (int32) and its share of the valid votes (float32).

    ``labels[m]`` is the vote of the track element observing ``point[m]``. IGNORE_LABEL votes
    do not count; a tie goes to the smallest label; a point without a valid vote gets
    IGNORE_LABEL and share 0.
    """
    labels = np.asarray(labels, np.int64)
    if (labels < 0).any():
        raise ValueError("semantic labels must be non-negative integers")
    valid = labels != IGNORE_LABEL
    voter, vote = point[valid], labels[valid]
    result = np.full(num_points, IGNORE_LABEL, np.int32)
    share = np.zeros(num_points, np.float32)
    if len(vote) == 0:
        return result, share
    stride = int(vote.max()) + 1
    keys, counts = np.unique(voter * stride + vote, return_counts=True)
    key_point, key_label = np.divmod(keys, stride)
    # Per point: most votes first, then the smallest label; keep each point's first row.
    order = np.lexsort((key_label, -counts, key_point))
    first = order[np.r_[True, key_point[order][1:] != key_point[order][:-1]]]
    winners = key_point[first]
    result[winners] = key_label[first]
    share[winners] = counts[first] / np.bincount(voter, minlength=num_points)[winners]
    return result, share


def descriptor_medoids(descriptors: np.ndarray, point: np.ndarray, num_points: int) -> np.ndarray:
    """Per point, the index m of its medoid track element (-1 for a point without any).

    The medoid is the element whose descriptor has the smallest sum of L2 distances to the
    other descriptors of the track; ties go to the first element (image order), which makes
    it the first image's descriptor for every two-view track.
    """
    order = np.argsort(point, kind="stable")  # tracks contiguous, each in image order
    lengths = np.bincount(point, minlength=num_points)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    medoid = np.where(lengths > 0, starts, -1)  # the first element: right for tracks of 1-2
    for length in np.unique(lengths[lengths > 2]):
        group = np.flatnonzero(lengths == length)
        block = max(1, _MEDOID_BLOCK_ELEMENTS // int(length))
        for chunk in np.array_split(group, -(-len(group) // block)):
            elements = starts[chunk, None] + np.arange(length)
            medoid[chunk] = elements[np.arange(len(chunk)), _medoid_in_block(
                descriptors[order[elements]])]
    return np.where(medoid >= 0, order[np.maximum(medoid, 0)], -1)


def _medoid_in_block(block: np.ndarray) -> np.ndarray:
    """Index of the medoid of each (length, D) set of descriptors in a (n, length, D) block."""
    block = block.astype(np.float64)
    gram = block @ block.transpose(0, 2, 1)
    gram = 0.5 * (gram + gram.transpose(0, 2, 1))  # exact symmetry: equal sums tie exactly
    squared = np.einsum("nii->ni", gram)
    distances = np.sqrt(np.maximum(squared[:, :, None] + squared[:, None, :] - 2.0 * gram, 0.0))
    return np.argmin(distances.sum(axis=2), axis=1)


def point_attributes(
    points3d: np.ndarray, camera_centers: np.ndarray, tracks: Tracks,
    descriptors: np.ndarray, reprojection_errors: np.ndarray, labels: np.ndarray | None,
) -> dict[str, np.ndarray]:
    """Every per-point attribute of docs/data-formats.md, keyed by rlocs_core.point_attributes.

    ``descriptors`` and ``labels`` (None without a segmenter: no semantic attributes) have one
    row per track element; ``reprojection_errors`` one per point.
    """
    num_points = len(points3d)
    attributes = visibility_cones(points3d, camera_centers, tracks)
    attributes[REPROJECTION_ERROR_PX] = np.asarray(reprojection_errors, np.float64)
    medoid = descriptor_medoids(descriptors, tracks.point, num_points)
    source = np.stack([tracks.image[medoid], tracks.keypoint[medoid]], axis=1).reshape(-1, 2)
    source[medoid < 0] = -1
    attributes[DESCRIPTOR_SOURCE] = source.astype(np.int64)
    if labels is not None:
        label, share = semantic_votes(labels, tracks.point, num_points)
        attributes[SEMANTIC_LABEL] = label
        attributes[SEMANTIC_VOTE_SHARE] = share
    return attributes
