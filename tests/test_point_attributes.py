"""Per-point attributes against values worked out by hand, and their life in a map."""

import json

import numpy as np
import pytest

from rlocs_core.mapping.observation_constraints import (
    descriptor_medoids,
    point_attributes,
    semantic_votes,
    visibility_cones,
)
from rlocs_core.maps.scene_map import Tracks
from rlocs_core.maps.storage import FILES_KEY, MANIFEST, MAP_FORMAT_VERSION, load_map, save_map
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
from rlocs_core.segmentation.labels import sample_labels


def tracks_of(point: list[int], image: list[int], keypoint: list[int] | None = None) -> Tracks:
    keypoint = list(range(len(point))) if keypoint is None else keypoint
    return Tracks(np.array(point), np.array(image), np.array(keypoint))


def test_a_point_seen_from_two_perpendicular_cameras():
    # Rays (0,0,1) and (1,0,0): n at 45° to both, so the cone opens 2 x 45° = 90°.
    cones = visibility_cones(np.zeros((1, 3)), np.array([[0.0, 0, 2], [2.0, 0, 0]]),
                             tracks_of([0, 0], [0, 1]))
    assert cones[MAX_DISTANCE][0] == 2.0
    np.testing.assert_allclose(cones[MEAN_DIRECTION][0], [np.sqrt(0.5), 0, np.sqrt(0.5)])
    assert np.isclose(cones[CONE_APERTURE_DEG][0], 90.0)
    assert cones[TRACK_LENGTH][0] == 2


def test_cones_of_several_points_at_once():
    # Point 1 at (1,0,0) seen along +z at distances 1 and 5 and along +x at 3:
    # n ∝ (1,0,2), angles arccos(2/√5) = 26.57° and arccos(1/√5) = 63.43°, θ = 126.87°.
    points = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    centers = np.array([[0.0, 0, 2], [2.0, 0, 0], [1.0, 0, 1], [1.0, 0, 5], [4.0, 0, 0]])
    tracks = tracks_of([0, 0, 1, 1, 1], [0, 1, 2, 3, 4])
    cones = visibility_cones(points, centers, tracks)
    np.testing.assert_allclose(cones[MAX_DISTANCE], [2.0, 5.0])
    np.testing.assert_allclose(cones[MEAN_DIRECTION][1], np.array([1.0, 0, 2]) / np.sqrt(5))
    np.testing.assert_allclose(cones[CONE_APERTURE_DEG], [90.0, 2 * np.degrees(np.arccos(
        1 / np.sqrt(5)))])
    np.testing.assert_array_equal(cones[TRACK_LENGTH], [2, 3])


def test_label_vote_ignores_255_and_breaks_ties_towards_the_smallest_label():
    labels = np.array([7, 7, 2, 255,   3, 5, 5, 3,   255, 255,   9])
    point = np.array([0, 0, 0, 0,      1, 1, 1, 1,   2, 2,       4])
    label, share = semantic_votes(labels, point, num_points=5)
    np.testing.assert_array_equal(label, [7, 3, IGNORE_LABEL, IGNORE_LABEL, 9])
    np.testing.assert_allclose(share, [2 / 3, 0.5, 0.0, 0.0, 1.0])
    assert label.dtype == np.int32 and share.dtype == np.float32


def test_label_vote_does_not_depend_on_the_order_of_observations():
    rng = np.random.default_rng(0)
    labels = rng.choice([0, 1, 2, 13, 255], 500)
    point = rng.integers(0, 60, 500)
    label, share = semantic_votes(labels, point, 60)
    order = rng.permutation(500)
    np.testing.assert_array_equal(semantic_votes(labels[order], point[order], 60)[0], label)
    for p in range(60):
        votes = labels[(point == p) & (labels != IGNORE_LABEL)]
        if len(votes) == 0:
            assert label[p] == IGNORE_LABEL and share[p] == 0
            continue
        values, counts = np.unique(votes, return_counts=True)  # sorted: argmax = smallest
        assert label[p] == values[np.argmax(counts)]
        assert np.isclose(share[p], counts.max() / len(votes))


def test_labels_are_sampled_with_colmap_pixel_centres():
    label_map = np.arange(20).reshape(4, 5)  # pixel (i, j) has centre (j + 0.5, i + 0.5)
    keypoints = np.array([[0.5, 0.5], [1.99, 0.0], [4.9999, 3.9999], [5.2, -0.1], [2.0, 1.0]])
    np.testing.assert_array_equal(sample_labels(label_map, keypoints), [0, 1, 19, 4, 7])


def test_the_medoid_is_the_central_descriptor():
    # Point 0: (5,0) is 5 from both others (sum 10) where the ends sum 15.
    # Point 1, two views: both sums are equal; the first in image order wins.
    descriptors = np.array([[0.0, 0], [5, 0], [10, 0], [3, 3], [1, 1]], np.float32)
    point = np.array([0, 0, 0, 1, 1])
    np.testing.assert_array_equal(descriptor_medoids(descriptors, point, 2), [1, 3])


def test_medoids_of_mixed_track_lengths_match_brute_force():
    rng = np.random.default_rng(1)
    point = rng.integers(0, 300, 1500)
    descriptors = rng.normal(size=(1500, 16)).astype(np.float32)
    medoid = descriptor_medoids(descriptors, point, 300)
    for p in range(300):
        rows = np.flatnonzero(point == p)
        if len(rows) == 0:
            assert medoid[p] == -1
            continue
        sums = np.linalg.norm(descriptors[rows, None] - descriptors[None, rows], axis=2).sum(1)
        assert medoid[p] == rows[np.argmin(sums)]


def test_point_attributes_name_the_medoid_by_image_and_keypoint():
    tracks = tracks_of([0, 1, 0, 1, 0], [0, 0, 1, 1, 2], [4, 8, 6, 2, 9])
    descriptors = np.array([[0.0], [7.0], [5.0], [7.5], [10.0]], np.float32)
    centers = np.array([[0.0, 0, 2], [2.0, 0, 0], [0.0, 2, 0]])
    attributes = point_attributes(np.zeros((2, 3)), centers, tracks, descriptors,
                                  np.array([0.5, 0.25]), np.array([7, 7, 2, 255, 7]))
    np.testing.assert_array_equal(attributes[DESCRIPTOR_SOURCE], [[1, 6], [0, 8]])
    np.testing.assert_array_equal(attributes[SEMANTIC_LABEL], [7, 7])
    np.testing.assert_allclose(attributes[SEMANTIC_VOTE_SHARE], [2 / 3, 1.0])
    np.testing.assert_array_equal(attributes[REPROJECTION_ERROR_PX], [0.5, 0.25])
    no_labels = point_attributes(np.zeros((2, 3)), centers, tracks, descriptors,
                                 np.array([0.5, 0.25]), None)
    assert SEMANTIC_LABEL not in no_labels and SEMANTIC_VOTE_SHARE not in no_labels


def test_a_map_stores_every_attribute_and_round_trips(small_map, tmp_path):
    scene_map = load_map(small_map)
    num_points = len(scene_map.points3d)
    written = json.loads((small_map / MANIFEST).read_text())
    assert written["format_version"] == MAP_FORMAT_VERSION
    assert scene_map.manifest.segmenter is None and not scene_map.has_semantics
    shapes = {MAX_DISTANCE: (num_points,), MEAN_DIRECTION: (num_points, 3),
              CONE_APERTURE_DEG: (num_points,), TRACK_LENGTH: (num_points,),
              REPROJECTION_ERROR_PX: (num_points,), DESCRIPTOR_SOURCE: (num_points, 2)}
    assert {k: v.shape for k, v in scene_map.point_attributes.items()} == shapes
    save_map(scene_map, tmp_path / "copy")
    again = load_map(tmp_path / "copy")
    assert again.manifest == scene_map.manifest
    # File sizes are recorded per save (docs/robustness.md); the rest of the file, key
    # order included, must round-trip through the model.
    rewritten = json.loads((tmp_path / "copy" / MANIFEST).read_text())
    assert set(rewritten.pop(FILES_KEY)) == set(written.pop(FILES_KEY))
    assert list(rewritten.items()) == list(written.items())
    for name, values in scene_map.point_attributes.items():
        assert again.point_attributes[name].dtype == values.dtype
        np.testing.assert_array_equal(again.point_attributes[name], values)


def test_medoid_descriptors_come_from_the_track(small_map):
    scene_map = load_map(small_map)
    descriptors, point_index = scene_map.point_descriptors("medoid")
    np.testing.assert_array_equal(point_index, np.arange(len(scene_map.points3d)))
    assert descriptors.dtype == np.float32
    names = [image.name for image in scene_map.images]
    for p, (image, keypoint) in enumerate(scene_map.point_attributes[DESCRIPTOR_SOURCE]):
        assert scene_map.point_ids[names[image]][keypoint] == p  # an element of p's track
        np.testing.assert_array_equal(
            descriptors[p], scene_map.features[names[image]].descriptors[keypoint])


def test_all_descriptors_are_every_track_element(small_map):
    scene_map = load_map(small_map)
    descriptors, point_index = scene_map.point_descriptors("all")
    lengths = scene_map.point_attributes[TRACK_LENGTH]
    assert len(descriptors) == len(point_index) == lengths.sum()
    np.testing.assert_array_equal(np.bincount(point_index, minlength=len(lengths)), lengths)
    expected = np.concatenate([
        scene_map.features[image.name].descriptors[scene_map.point_ids[image.name] >= 0]
        for image in scene_map.images
    ])
    np.testing.assert_array_equal(descriptors, expected)
    with pytest.raises(ValueError, match="medoid"):
        scene_map.point_descriptors("mean")
