import numpy as np

from rlocs_core.features import Matches
from rlocs_core.geometry import Camera, Pose
from rlocs_core.mapping.two_view import epipolar_inliers, sampson_distances_px
from rlocs_core.retrieval.pairs import pose_proximity_pairs, retrieval_pairs, top_k

CAMERA = Camera("SIMPLE_RADIAL", 640, 480, (500.0, 320.0, 240.0, -0.05))


def test_epipolar_check_keeps_true_matches_and_drops_wrong_ones():
    rng = np.random.default_rng(0)
    first = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.zeros(3))
    second = Pose.from_quaternion(np.array([0.995, 0, 0.0998, 0]), np.array([-1.0, 0.0, 0.1]))
    points = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1, 1, 200),
                              rng.uniform(4, 8, 200)])
    keypoints1 = CAMERA.project(first.transform(points))
    keypoints2 = CAMERA.project(second.transform(points))
    keypoints2[150:] = rng.uniform([0, 0], [640, 480], (50, 2))  # 50 wrong matches
    matches = Matches(np.stack([np.arange(200)] * 2, axis=1), np.ones(200, np.float32))
    distances = sampson_distances_px(keypoints1, CAMERA, first, keypoints2, CAMERA, second,
                                     matches)
    assert distances[:150].max() < 1e-6  # exact, distortion included
    kept = epipolar_inliers(keypoints1, CAMERA, first, keypoints2, CAMERA, second, matches, 2.0)
    kept_rows = set(kept.indices[:, 0])
    assert set(range(150)) <= kept_rows
    assert len(kept_rows - set(range(150))) <= 3  # a random point may fall near its line


def test_top_k_orders_by_similarity_and_clamps_k():
    database = np.eye(4, dtype=np.float32)
    query = np.array([0.1, 0.9, 0.3, 0.0], np.float32)
    assert top_k(query, database, 3).tolist() == [[1, 2, 0]]
    assert top_k(query, database, 10).shape == (1, 4)


def test_retrieval_pairs_are_unique_and_exclude_self():
    rng = np.random.default_rng(1)
    descriptors = rng.normal(size=(6, 8))
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    pairs = retrieval_pairs(descriptors, 2)
    assert all(i < j for i, j in pairs) and len(pairs) == len(set(pairs))
    similarity = descriptors @ descriptors.T
    np.fill_diagonal(similarity, -np.inf)
    for i in range(6):
        best = int(np.argmax(similarity[i]))
        assert (min(i, best), max(i, best)) in pairs


def test_pose_proximity_pairs_skip_cameras_facing_away():
    facing = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.zeros(3))
    behind = Pose.from_quaternion(np.array([0.0, 0, 1.0, 0]), np.zeros(3))  # turned 180°
    poses = [
        Pose(facing.rotation, -facing.rotation @ np.array([0.0, 0, 0])),
        Pose(facing.rotation, -facing.rotation @ np.array([1.0, 0, 0])),
        Pose(behind.rotation, -behind.rotation @ np.array([0.2, 0, 0])),
        Pose(facing.rotation, -facing.rotation @ np.array([5.0, 0, 0])),
    ]
    pairs = pose_proximity_pairs(poses, 1)
    assert (0, 1) in pairs and (1, 3) in pairs
    assert all(2 not in pair for pair in pairs)


def test_cameras_sharing_a_centre_verify_no_match():
    """InLoc cutouts of one scan: same centre, other rotation. E = 0, so every Sampson
    distance is 0 and random matches used to pass; such a pair verifies nothing."""
    rng = np.random.default_rng(2)
    first = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.zeros(3))
    turned = Pose.from_quaternion(np.array([0.924, 0, 0.383, 0]), np.zeros(3))
    keypoints1, keypoints2 = (rng.uniform([0, 0], [640, 480], (100, 2)) for _ in range(2))
    matches = Matches(np.stack([np.arange(100)] * 2, axis=1), np.ones(100, np.float32))
    kept = epipolar_inliers(keypoints1, CAMERA, first, keypoints2, CAMERA, turned, matches, 4.0)
    assert len(kept) == 0 and kept.indices.shape == (0, 2)
    # 2 cm apart the check applies again, and random matches mostly fail it.
    moved = Pose(turned.rotation, -turned.rotation @ np.array([0.02, 0.0, 0.0]))
    kept = epipolar_inliers(keypoints1, CAMERA, first, keypoints2, CAMERA, moved, matches, 4.0)
    assert len(kept) < 20


def test_pose_proximity_pairs_skip_cameras_sharing_a_centre():
    facing = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.zeros(3))
    turned = Pose.from_quaternion(np.array([0.966, 0, 0.259, 0]), np.zeros(3))  # 30° about y
    poses = [Pose(rotation, -rotation @ centre) for rotation, centre in [
        (facing.rotation, np.zeros(3)), (turned.rotation, np.zeros(3)),
        (facing.rotation, np.array([1.0, 0, 0])), (turned.rotation, np.array([1.0, 0, 0]))]]
    pairs = pose_proximity_pairs(poses, 1)
    assert (0, 1) not in pairs and (2, 3) not in pairs
    # each image still gets its nearest camera with a baseline (1 m away)
    assert {index for pair in pairs for index in pair} == {0, 1, 2, 3}
