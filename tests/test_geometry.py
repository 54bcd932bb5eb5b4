import numpy as np
import pytest

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose, position_error, rotation_error_deg


def random_pose(seed: int) -> Pose:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return Pose.from_quaternion(q / np.linalg.norm(q), rng.normal(size=3))


def test_quaternion_round_trip_and_positive_w():
    pose = random_pose(0)
    again = Pose.from_quaternion(pose.quaternion, pose.translation)
    np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-12)
    assert pose.quaternion[0] >= 0


def test_center_is_where_the_camera_maps_to_origin():
    pose = random_pose(1)
    np.testing.assert_allclose(pose.transform(pose.center[None])[0], 0.0, atol=1e-12)


def test_compose_with_inverse_is_identity():
    pose = random_pose(2)
    both = pose.compose(pose.inverse())
    np.testing.assert_allclose(both.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(both.translation, 0.0, atol=1e-12)


def test_pycolmap_round_trip():
    pose = random_pose(3)
    again = Pose.from_pycolmap(pose.to_pycolmap())
    np.testing.assert_allclose(again.rotation, pose.rotation, atol=1e-12)
    np.testing.assert_allclose(again.translation, pose.translation, atol=1e-12)


def test_errors_of_a_known_perturbation():
    pose = random_pose(4)
    turn = Pose.from_quaternion(np.array([np.cos(np.radians(5)), 0, np.sin(np.radians(5)), 0]),
                                np.zeros(3))
    moved = Pose(turn.rotation @ pose.rotation, turn.rotation @ pose.translation)
    assert rotation_error_deg(moved, pose) == pytest.approx(10.0)
    assert position_error(moved, pose) == pytest.approx(0.0, abs=1e-12)
    shifted = Pose(pose.rotation, pose.translation + np.array([0.0, 0.3, 0.4]))
    assert position_error(shifted, pose) == pytest.approx(0.5)


def test_projection_uses_colmap_pixel_centres():
    camera = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))
    np.testing.assert_allclose(camera.project(np.array([[0.0, 0.0, 2.0]])), [[320.0, 240.0]])


def test_unsupported_camera_model_is_named():
    with pytest.raises(InputError, match="FISHEYE"):
        Camera("FISHEYE", 10, 10, (1.0,))
    with pytest.raises(InputError, match="takes 4 parameters"):
        Camera("PINHOLE", 10, 10, (1.0, 2.0))


def test_poses_compare_by_identity_and_never_raise():
    """The generated ``==`` compared the arrays and raised ("truth value of an array is
    ambiguous"); poses are compared by identity, and by their errors where it matters."""
    rotation = np.eye(3)
    first, second = Pose(rotation, np.zeros(3)), Pose(rotation, np.zeros(3))
    assert (first == second) is False and first != Pose(rotation, np.ones(3))
    assert first == first and len({first, second}) == 2  # hashed by identity too
