"""Triangulation with known poses, on exact synthetic correspondences."""

import re
from pathlib import Path

import numpy as np
import pycolmap

from rlocs_core.features import Features, Matches
from rlocs_core.geometry import Camera, Pose
from rlocs_core.mapping.triangulation import TriangulationInput, triangulate

CAMERA = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))


def looking_at_origin(center: np.ndarray) -> Pose:
    forward = -center / np.linalg.norm(center)
    right = np.cross(forward, [0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return Pose(rotation, -rotation @ center)


def scene(noise_px: float = 0.0, xs: tuple[float, ...] = (-1.5, 0.0, 1.5),
          offsets_px: np.ndarray | None = None):
    """300 points in a 2 m cube seen by cameras at (x, 0.2, -6); every pair matched exactly.

    ``offsets_px[i]`` (300, 2) is added to the keypoints of image i."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (300, 3))
    poses = [looking_at_origin(np.array([x, 0.2, -6.0])) for x in xs]
    names = [f"im{i}.png" for i in range(len(xs))]
    features = {}
    for i, (name, pose) in enumerate(zip(names, poses, strict=True)):
        pixels = CAMERA.project(pose.transform(points)) + rng.normal(0, noise_px, (300, 2))
        if offsets_px is not None:
            pixels += offsets_px[i]
        features[name] = Features(pixels.astype(np.float32), np.ones(300, np.float32),
                                  np.zeros((300, 4), np.float32))
    identity = Matches(np.stack([np.arange(300)] * 2, axis=1), np.ones(300, np.float32))
    verified = {(a, b): identity for i, a in enumerate(names) for b in names[i + 1:]}
    data = TriangulationInput(names, [CAMERA] * len(xs), poses, features, verified, Path("."))
    return points, poses, data


def test_exact_correspondences_give_the_true_points():
    truth, _, data = scene()
    result = triangulate(data, 4.0, 1.5)
    assert len(result.points3d) == 300
    ids = result.point_ids["im0.png"]
    np.testing.assert_allclose(result.points3d[ids], truth, atol=1e-4)
    for name in data.names:  # every keypoint observes the same point in all three images
        np.testing.assert_array_equal(result.point_ids[name], ids)


def test_colmap_log_level_is_quiet_only_while_triangulating(capfd):
    """COLMAP's level is process-wide: triangulation must give the caller's back."""
    before = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 1
    try:
        triangulate(scene()[2], 4.0, 1.5)
        assert pycolmap.logging.minloglevel == 1
    finally:
        pycolmap.logging.minloglevel = before
    assert not re.search(r"^I\d{4}", capfd.readouterr().err, re.M)  # no INFO line (glog)


def test_noisy_correspondences_are_refined_and_filtered():
    truth, _, data = scene(noise_px=0.5)
    result = triangulate(data, 1.0, 1.5)
    assert 0.25 < result.errors.mean() < 0.6  # the noise level, not more
    assert (result.errors <= 1.0).all()
    ids = result.point_ids["im0.png"]
    kept = ids >= 0
    assert kept.mean() > 0.8
    assert np.median(np.linalg.norm(result.points3d[ids[kept]] - truth[kept], axis=1)) < 0.02


def test_a_pair_without_matches_adds_no_points():
    _, _, data = scene()
    empty = Matches.empty()
    data.verified.update({pair: empty for pair in data.verified})
    assert len(triangulate(data, 4.0, 1.5).points3d) == 0


def test_the_stored_error_is_the_mean_reprojection_error_over_the_track():
    _, poses, data = scene(noise_px=1.0)
    result = triangulate(data, 4.0, 1.5)
    errors = [[] for _ in result.points3d]
    for name, pose in zip(data.names, poses, strict=True):
        ids = result.point_ids[name]
        seen = np.flatnonzero(ids >= 0)
        projected = CAMERA.project(pose.transform(result.points3d[ids[seen]]))
        distances = np.linalg.norm(projected - data.features[name].keypoints[seen], axis=1)
        for point, distance in zip(ids[seen], distances, strict=True):
            errors[point].append(distance)
    assert all(len(e) >= 2 for e in errors)
    np.testing.assert_allclose(result.errors, [np.mean(e) for e in errors], atol=1e-4)


def test_a_smaller_minimum_angle_keeps_low_parallax_points():
    # A 10 cm baseline at 6 m: every point is triangulated under about 1°.
    _, _, data = scene(xs=(-0.05, 0.05))
    assert len(triangulate(data, 4.0, 0.5).points3d) == 300
    assert len(triangulate(data, 4.0, 1.5).points3d) == 0


def test_the_reprojection_limit_holds_in_every_triangulation_step():
    # Half the keypoints of the third image are 20 px off, along its epipolar lines with the
    # others: each pair alone would triangulate them, at a wrong depth. A 4 px limit must
    # keep them out of every track (COLMAP's default 2° creation limit let them in);
    # a 30 px limit must keep them all.
    offsets = np.zeros((3, 300, 2))
    offsets[2, :150, 0] = 20.0
    truth, _, data = scene(offsets_px=offsets)
    strict = triangulate(data, 4.0, 1.5)
    third = strict.point_ids["im2.png"]
    assert (third[:150] == -1).all() and (third[150:] >= 0).all()
    ids = strict.point_ids["im0.png"]
    assert (ids >= 0).all()
    np.testing.assert_allclose(strict.points3d[ids], truth, atol=1e-3)
    lenient = triangulate(data, 30.0, 1.5)
    assert (lenient.point_ids["im2.png"] >= 0).all()
    assert 4.0 < lenient.errors.max() <= 30.0
