"""PoseSolver.refine: the least-squares pose of known inliers, used by Module IV's
Monte-Carlo uncertainty."""

import numpy as np
import pytest

from rlocs_core.geometry import Camera, Pose, position_error, rotation_error_deg
from rlocs_core.interfaces import PoseSolver
from rlocs_core.registry.discovery import default_registry

CAMERA = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))
TRUTH = Pose.from_quaternion(np.array([0.99, 0.05, -0.1, 0.02]) / np.linalg.norm(
    [0.99, 0.05, -0.1, 0.02]), np.array([0.3, -0.2, 4.0]))


def _inliers(noise_px: float = 0.0, num: int = 60, seed: int = 0):
    rng = np.random.default_rng(seed)
    points_cam = np.column_stack([rng.uniform(-2, 2, num), rng.uniform(-1.5, 1.5, num),
                                  rng.uniform(2, 6, num)])
    pixels = CAMERA.project(points_cam) + rng.normal(0, noise_px, (num, 2))
    return pixels, TRUTH.inverse().transform(points_cam)


def _perturbed() -> Pose:
    small = Pose.from_quaternion(np.array([0.9998, 0.01, -0.015, 0.005]) / np.linalg.norm(
        [0.9998, 0.01, -0.015, 0.005]), np.array([0.05, -0.03, 0.08]))
    return small.compose(TRUTH)


@pytest.mark.parametrize("name", ["pycolmap_lo_ransac", "opencv_ransac"])
def test_builtin_solvers_refine_a_perturbed_pose_to_the_truth(name):
    solver = default_registry().create("pose_solver", name, {})
    pixels, points = _inliers()
    start = _perturbed()
    assert position_error(start, TRUTH) > 0.05
    refined = solver.refine(pixels, points, CAMERA, start)
    assert position_error(refined, TRUTH) < 1e-6
    assert rotation_error_deg(refined, TRUTH) < 1e-5
    assert solver.refine(pixels[:3], points[:3], CAMERA, start) is None


def test_the_default_refine_solves_from_scratch():
    class SolveOnly(PoseSolver):
        name = "solve_only"

        def solve(self, points2d, points3d, camera):
            return default_registry().create("pose_solver", "pycolmap_lo_ransac", {}).solve(
                points2d, points3d, camera)

    pixels, points = _inliers(noise_px=0.3)
    refined = SolveOnly().refine(pixels, points, CAMERA, _perturbed())
    assert position_error(refined, TRUTH) < 0.02


def test_refine_many_on_threads_gives_each_subset_its_own_refine():
    import torch

    from tests.conftest import library_threads

    solver = default_registry().create("pose_solver", "pycolmap_lo_ransac", {})
    pixels, points = _inliers(noise_px=0.5, num=80)
    rng = np.random.default_rng(3)
    subsets = [rng.choice(80, size, replace=False) for size in (12, 30, 50) for _ in range(4)]
    start = _perturbed()
    with library_threads(2):
        assert torch.get_num_threads() == 2
        spread = solver.refine_many(pixels, points, CAMERA, start, subsets)
    alone = [solver.refine(pixels[s], points[s], CAMERA, start) for s in subsets]
    assert len(spread) == len(subsets)
    for threaded, serial in zip(spread, alone, strict=True):
        assert np.array_equal(threaded.rotation, serial.rotation)
        assert np.array_equal(threaded.translation, serial.translation)
