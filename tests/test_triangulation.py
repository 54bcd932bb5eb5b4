"""Triangulation with known poses, on exact synthetic correspondences."""

from pathlib import Path

import numpy as np

from rlocs_core.features import Features, Matches
from rlocs_core.geometry import Camera, Pose
from rlocs_core.observation_constraints import visibility_cones
from rlocs_core.triangulation import TriangulationInput, triangulate

CAMERA = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))


def looking_at_origin(center: np.ndarray) -> Pose:
    forward = -center / np.linalg.norm(center)
    right = np.cross(forward, [0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return Pose(rotation, -rotation @ center)


def scene(noise_px: float = 0.0):
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (300, 3))
    poses = [looking_at_origin(np.array([x, 0.2, -6.0])) for x in (-1.5, 0.0, 1.5)]
    names = [f"im{i}.png" for i in range(3)]
    features = {}
    for name, pose in zip(names, poses, strict=True):
        pixels = CAMERA.project(pose.transform(points)) + rng.normal(0, noise_px, (300, 2))
        features[name] = Features(pixels.astype(np.float32), np.ones(300, np.float32),
                                  np.zeros((300, 4), np.float32))
    identity = Matches(np.stack([np.arange(300)] * 2, axis=1), np.ones(300, np.float32))
    verified = {(names[0], names[1]): identity, (names[1], names[2]): identity,
                (names[0], names[2]): identity}
    data = TriangulationInput(names, [CAMERA] * 3, poses, features, verified, Path("."))
    return points, poses, data


def test_exact_correspondences_give_the_true_points():
    truth, _, data = scene()
    result = triangulate(data, 4.0, 1.5)
    assert len(result.points3d) == 300
    ids = result.point_ids["im0.png"]
    np.testing.assert_allclose(result.points3d[ids], truth, atol=1e-4)
    for name in data.names:  # every keypoint observes the same point in all three images
        np.testing.assert_array_equal(result.point_ids[name], ids)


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


def test_visibility_cones_follow_the_paper():
    points = np.array([[0.0, 0.0, 0.0]])
    centers = np.array([[0.0, 0.0, -2.0], [2.0, 0.0, 0.0]])
    cones = visibility_cones(points, centers, [np.array([0]), np.array([0])])
    assert cones["max_distance"][0] == 2.0
    np.testing.assert_allclose(cones["mean_direction"][0], [np.sqrt(0.5), 0, -np.sqrt(0.5)])
    assert np.isclose(cones["max_angle_deg"][0], 90.0)
    assert cones["track_length"][0] == 2
