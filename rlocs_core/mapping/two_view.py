"""Two-view checks that use the known poses of the mapping images."""

from __future__ import annotations

import numpy as np

from rlocs_core.features import Matches
from rlocs_core.geometry import MIN_BASELINE_M, Camera, Pose


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def sampson_distances_px(
    keypoints1: np.ndarray, camera1: Camera, pose1: Pose,
    keypoints2: np.ndarray, camera2: Camera, pose2: Pose, matches: Matches,
) -> np.ndarray:
    """Sampson distance of each match to the epipolar geometry of the known poses, in pixels.

    Works in normalised camera coordinates (so lens distortion is handled by the camera
    model) and converts to pixels with the mean focal length of the two cameras.
    """
    relative = pose2.compose(pose1.inverse())  # cam2_from_cam1
    essential = _skew(relative.translation) @ relative.rotation
    x1 = _normalised(camera1, keypoints1[matches.indices[:, 0]])
    x2 = _normalised(camera2, keypoints2[matches.indices[:, 1]])
    ex1 = x1 @ essential.T
    etx2 = x2 @ essential
    numerator = np.sum(x2 * ex1, axis=1) ** 2
    denominator = ex1[:, 0] ** 2 + ex1[:, 1] ** 2 + etx2[:, 0] ** 2 + etx2[:, 1] ** 2
    sampson = np.sqrt(numerator / np.maximum(denominator, 1e-18))
    return sampson * 0.5 * (_mean_focal(camera1) + _mean_focal(camera2))


def epipolar_inliers(
    keypoints1: np.ndarray, camera1: Camera, pose1: Pose,
    keypoints2: np.ndarray, camera2: Camera, pose2: Pose,
    matches: Matches, max_error_px: float,
) -> Matches:
    """The matches within ``max_error_px`` (Sampson) of the known epipolar geometry; none
    for cameras less than ``MIN_BASELINE_M`` apart, whose epipolar geometry is undefined (a
    zero essential matrix would "verify" every match, outliers included)."""
    if len(matches) == 0:
        return matches
    if np.linalg.norm(pose1.center - pose2.center) < MIN_BASELINE_M:
        return Matches(matches.indices[:0], matches.scores[:0])
    keep = sampson_distances_px(
        keypoints1, camera1, pose1, keypoints2, camera2, pose2, matches
    ) < max_error_px
    return Matches(matches.indices[keep], matches.scores[keep])


def _normalised(camera: Camera, pixels: np.ndarray) -> np.ndarray:
    points = camera.to_pycolmap().cam_from_img(np.asarray(pixels, np.float64))
    return np.hstack([points, np.ones((len(points), 1))])


def _mean_focal(camera: Camera) -> float:
    k = camera.calibration_matrix()
    return 0.5 * (k[0, 0] + k[1, 1])
