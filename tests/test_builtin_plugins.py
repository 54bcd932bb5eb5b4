"""Behaviour of the built-in plugins beyond the shared contract."""

import cv2
import numpy as np
import pytest

from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.testing import check_pose_solver, textured_image
from rlocs_plugins.dense_sift import dense_sift_grid
from rlocs_plugins.densevlad import DenseVLAD, DenseVladParams
from rlocs_plugins.mnn_matcher import MnnParams, MutualNearestNeighbourMatcher
from rlocs_plugins.opencv_pnp import OpenCVPnPSolver
from rlocs_plugins.pycolmap_pnp import PycolmapPoseSolver
from rlocs_plugins.sift import OpenCVSift, SiftParams
from rlocs_plugins.vlad_codebook import DescriptorReservoir, VladCodebook, VladParams


def test_sift_keypoints_are_in_colmap_pixel_convention():
    image = np.zeros((200, 200), np.uint8)
    # A blob centred on pixel (row 100, col 120): COLMAP coordinates (120.5, 100.5).
    cv2.circle(image, (120, 100), 6, 255, -1)
    image = cv2.GaussianBlur(image, (0, 0), 2.0)
    features = OpenCVSift().extract(np.dstack([image] * 3))
    distance = np.linalg.norm(features.keypoints - [120.5, 100.5], axis=1)
    assert distance.min() < 0.15


def test_sift_respects_max_keypoints_and_sorts_by_score():
    features = OpenCVSift(SiftParams(max_keypoints=50)).extract(textured_image())
    assert len(features) <= 50
    assert np.all(np.diff(features.scores) <= 0)


def test_sift_max_size_detects_on_the_downscaled_image_in_original_pixels():
    """A 2x enlarged image with ``max_size`` at the original size is detected as the
    original was: the same keypoints, at twice the coordinates (COLMAP convention)."""
    small = textured_image(3, 240, 320)
    large = cv2.resize(small, (640, 480), interpolation=cv2.INTER_CUBIC)
    params = {"max_keypoints": 300}
    reference = OpenCVSift(SiftParams(**params)).extract(small)
    resized = OpenCVSift(SiftParams(**params, max_size=320)).extract(large)
    nearest = np.linalg.norm(resized.keypoints[:, None] - 2.0 * reference.keypoints[None], axis=2)
    assert np.median(nearest.min(axis=1)) < 1.0
    assert resized.keypoints[:, 0].max() > 320  # in the enlarged image's pixels
    unscaled = OpenCVSift(SiftParams(**params, max_size=640)).extract(large)
    full = OpenCVSift(SiftParams(**params)).extract(large)
    np.testing.assert_array_equal(unscaled.keypoints, full.keypoints)


def test_rootsift_descriptors_are_unit_norm_and_non_negative():
    features = OpenCVSift().extract(textured_image())
    np.testing.assert_allclose(np.linalg.norm(features.descriptors, axis=1), 1.0, atol=1e-5)
    assert (features.descriptors >= 0).all()


def brute_force(a: np.ndarray, b: np.ndarray, ratio: float) -> set[tuple[int, int]]:
    distance = np.linalg.norm(a[:, None] - b[None], axis=2)
    order = np.argsort(distance, axis=1)
    pairs = set()
    for i in range(len(a)):
        j, second = order[i, 0], order[i, 1]
        passes_ratio = ratio >= 1.0 or distance[i, j] < ratio * distance[i, second]
        if passes_ratio and np.argmin(distance[:, j]) == i:
            pairs.add((i, int(j)))
    return pairs


def features_of(descriptors: np.ndarray) -> Features:
    n = len(descriptors)
    return Features(np.zeros((n, 2), np.float32), np.ones(n, np.float32),
                    descriptors.astype(np.float32))


@pytest.mark.parametrize("ratio", [0.7, 0.9, 1.0])
def test_mnn_equals_brute_force_reference(ratio):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(300, 16))
    b = np.vstack([a[:200] + rng.normal(0, 0.3, (200, 16)), rng.normal(size=(150, 16))])
    matches = MutualNearestNeighbourMatcher(MnnParams(ratio_threshold=ratio)).match(
        features_of(a), features_of(b))
    found = {tuple(map(int, pair)) for pair in matches.indices}
    assert found == brute_force(a, b, ratio)


def test_mnn_max_distance_drops_far_pairs():
    a = np.eye(4, dtype=np.float32)
    b = a * 3.0
    close = MutualNearestNeighbourMatcher(MnnParams(ratio_threshold=1.0, max_distance=1.0))
    assert len(close.match(features_of(a), features_of(b))) == 0


def test_vlad_residual_sums_equal_a_dense_one_hot_product():
    rows = np.random.default_rng(0).random((500, 16), dtype=np.float32)
    reservoir = DescriptorReservoir(1000, seed=0)
    reservoir.add(rows)
    codebook = VladCodebook("test", VladParams(clusters=8))
    codebook.fit(reservoir)
    assignment = np.linalg.norm(rows[:, None] - codebook.centroids[None], axis=2).argmin(axis=1)
    one_hot = np.eye(8, dtype=np.float64)[assignment]
    expected = one_hot.T @ rows - one_hot.sum(axis=0)[:, None] * codebook.centroids
    np.testing.assert_allclose(codebook.residual_sums(rows, assignment), expected, atol=1e-4)


@pytest.mark.parametrize("dense_sift", ["opencv", "histograms"])
def test_densevlad_retrieves_the_overlapping_view_with_either_dense_sift(dense_sift):
    base = cv2.resize(textured_image(5, 480, 640), (640, 480))
    views = [base[:, :400], base[:, 240:], textured_image(9, 480, 400)]
    descriptor = DenseVLAD(DenseVladParams(clusters=16, dense_sift=dense_sift))
    descriptor.fit(iter(views))
    query = descriptor.describe(base[:, 40:440])
    similarity = np.array([descriptor.describe(v) @ query for v in views])
    assert similarity.argmax() == 0


def test_gradient_histograms_put_an_edge_in_its_orientation_bins():
    """A vertical step (dark left, bright right) has gradients along +x: bin 0 of 8, with
    no energy in the opposite direction (bin 4)."""
    image = np.zeros((64, 64), np.uint8)
    image[:, 32:] = 200
    descriptors = dense_sift_grid(image, np.array([32.0]), np.array([32.0]), [16.0])
    histograms = descriptors.reshape(4, 4, 8).sum(axis=(0, 1))
    assert descriptors.shape == (1, 128) and descriptors.dtype == np.uint8
    assert histograms.argmax() == 0 and histograms[4] == 0


def test_densevlad_refuses_a_codebook_of_another_size():
    descriptor = DenseVLAD(DenseVladParams(clusters=8))
    descriptor.fit(iter([textured_image(1)]))
    other = DenseVLAD(DenseVladParams(clusters=16))
    with pytest.raises(InputError, match="clusters=16"):
        other.load_state(descriptor.state())


def test_densevlad_fit_is_reproducible():
    images = [textured_image(s) for s in range(2)]
    first, second = DenseVLAD(DenseVladParams(clusters=8)), DenseVLAD(DenseVladParams(clusters=8))
    first.fit(iter(images))
    second.fit(iter(images))
    np.testing.assert_array_equal(first.state()["centroids"], second.state()["centroids"])


@pytest.mark.parametrize("solver", [PycolmapPoseSolver(), OpenCVPnPSolver()])
def test_pose_solvers_survive_many_outliers(solver):
    check_pose_solver(solver, outlier_ratio=0.6)


def test_pose_solvers_are_reproducible():
    first = check_pose_solver(PycolmapPoseSolver())
    second = check_pose_solver(PycolmapPoseSolver())
    np.testing.assert_array_equal(first.cam_from_world.rotation, second.cam_from_world.rotation)


def test_opencv_default_upscale_bias_is_what_precise_upscale_removes():
    image = np.zeros((200, 200), np.uint8)
    cv2.circle(image, (120, 100), 6, 255, -1)
    image = np.dstack([cv2.GaussianBlur(image, (0, 0), 2.0)] * 3)
    biased = OpenCVSift(SiftParams(precise_upscale=False)).extract(image)
    np.testing.assert_allclose(biased.keypoints[0], [120.75, 100.75], atol=0.05)


@pytest.mark.parametrize("solver", [PycolmapPoseSolver(), OpenCVPnPSolver()])
@pytest.mark.parametrize(("model", "params"), [
    ("SIMPLE_RADIAL", (500.0, 320.0, 240.0, -0.08)),
    ("OPENCV", (500.0, 505.0, 321.0, 239.0, -0.1, 0.02, 0.001, -0.002)),
])
def test_pose_solvers_handle_lens_distortion(solver, model, params):
    from rlocs_core.geometry import Camera, Pose, rotation_error_deg

    rng = np.random.default_rng(1)
    camera = Camera(model, 640, 480, params)
    truth = Pose.from_quaternion(np.array([1.0, 0.05, -0.1, 0.02]) / np.linalg.norm(
        [1.0, 0.05, -0.1, 0.02]), np.array([0.1, 0.2, 3.0]))
    points_cam = np.column_stack([rng.uniform(-2, 2, 150), rng.uniform(-1.5, 1.5, 150),
                                  rng.uniform(2, 5, 150)])
    pixels = camera.project(points_cam)
    estimate = solver.solve(pixels, truth.inverse().transform(points_cam), camera)
    assert estimate is not None and estimate.num_inliers > 140
    assert np.linalg.norm(estimate.cam_from_world.center - truth.center) < 1e-3
    assert rotation_error_deg(estimate.cam_from_world, truth) < 0.01
