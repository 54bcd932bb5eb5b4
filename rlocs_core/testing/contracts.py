"""The contracts of DESIGN.md's plugin kinds, as plain assertions on small real inputs."""

from __future__ import annotations

import numpy as np

from rlocs_core.features import Features, Matches, PoseEstimate
from rlocs_core.geometry import Camera, Pose, rotation_error_deg
from rlocs_core.interfaces import (
    FilterContext,
    GlobalDescriptor,
    LocalFeature,
    Matcher,
    ObservationFilter,
    Plugin,
    PoseSolver,
    Segmenter,
)


def textured_image(seed: int = 0, height: int = 240, width: int = 320) -> np.ndarray:
    """An RGB uint8 image of random blobs and edges: plenty of corners for any detector."""
    import cv2

    rng = np.random.default_rng(seed)
    image = np.full((height, width, 3), 128, np.uint8)
    for _ in range(120):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        if rng.random() < 0.5:
            radius = int(rng.integers(3, 20))
            cv2.circle(image, centre, radius, colour, -1)
        else:
            size = rng.integers(4, 30, 2)
            corner = (centre[0] + int(size[0]), centre[1] + int(size[1]))
            cv2.rectangle(image, centre, corner, colour, -1)
    return image


def check_local_feature(plugin: LocalFeature) -> Features:
    image = textured_image()
    features = plugin.extract(image)
    assert isinstance(features, Features)
    n = len(features)
    assert n > 0, "no keypoints on a richly textured image"
    assert features.keypoints.dtype == np.float32 and features.keypoints.shape == (n, 2)
    assert features.scores.shape == (n,) and features.descriptors.shape[0] == n
    height, width = image.shape[:2]
    x, y = features.keypoints[:, 0], features.keypoints[:, 1]
    assert (x >= 0).all() and (x <= width).all() and (y >= 0).all() and (y <= height).all(), (
        "keypoints must lie in the image, in COLMAP pixel convention"
    )
    again = plugin.extract(image)
    np.testing.assert_array_equal(features.keypoints, again.keypoints, "extraction not repeatable")
    return features


def check_matcher(plugin: Matcher, features: Features) -> None:
    permutation = np.random.default_rng(0).permutation(len(features))
    matches = plugin.match(features, features.subset(permutation))
    assert isinstance(matches, Matches)
    assert matches.indices.dtype.kind == "i" and matches.scores.shape == (len(matches),)
    assert len(matches) > 0.5 * len(features), "identical features should mostly match"
    inverse = np.argsort(permutation)
    correct = inverse[matches.indices[:, 0]] == matches.indices[:, 1]
    assert correct.mean() > 0.95, "matching a set with its permutation must find the permutation"
    empty = features.subset(np.zeros(0, np.int64))
    assert len(plugin.match(empty, features)) == 0 and len(plugin.match(features, empty)) == 0


def check_global_descriptor(plugin: GlobalDescriptor) -> None:
    images = [textured_image(seed) for seed in range(4)]
    if plugin.requires_fit:
        plugin.fit(iter(images))
    vectors = np.stack([plugin.describe(image) for image in images])
    assert vectors.dtype == np.float32 and vectors.ndim == 2
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-4)
    shifted = np.roll(images[0], 7, axis=1)
    similarity = vectors @ plugin.describe(shifted)
    assert similarity.argmax() == 0, "a shifted image must be most similar to its original"
    state = plugin.state()
    if plugin.requires_fit:
        fresh = type(plugin)(plugin.params)
        fresh.load_state(state)
        np.testing.assert_allclose(fresh.describe(images[1]), vectors[1], atol=1e-5)


def check_named_global_descriptor(plugin: GlobalDescriptor, names: list[str]) -> np.ndarray:
    """The contract of a descriptor looked up by image name (``describes_pixels = False``):
    for ``names`` it holds, (D,) float32 unit vectors of one D, repeatable, and independent
    of the pixels passed along. Returns the (len(names), D) vectors."""
    assert not plugin.describes_pixels, "pixel descriptors run check_global_descriptor"
    assert type(plugin).describe_named is not GlobalDescriptor.describe_named, (
        "a descriptor looked up by name must override describe_named"
    )
    assert names, "give the names of a few images the plugin holds"
    image, other = textured_image(0), textured_image(1)
    vectors = [plugin.describe_named(name, image) for name in names]
    for name, vector in zip(names, vectors, strict=True):
        assert vector.dtype == np.float32 and vector.ndim == 1, (
            f"{name}: got {vector.dtype} {vector.shape}, want (D,) float32")
        assert vector.shape == vectors[0].shape, f"{name}: every name needs one dimension D"
        np.testing.assert_allclose(np.linalg.norm(vector), 1.0, atol=1e-4, err_msg=name)
        np.testing.assert_array_equal(plugin.describe_named(name, other), vector,
                                      f"{name}: a name's descriptor must not depend on pixels")
    return np.stack(vectors)


def check_pose_solver(plugin: PoseSolver, outlier_ratio: float = 0.3) -> PoseEstimate:
    rng = np.random.default_rng(0)
    camera = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))
    truth = Pose.from_quaternion(np.array([0.98, 0.1, -0.15, 0.05]) / np.linalg.norm(
        [0.98, 0.1, -0.15, 0.05]), np.array([0.3, -0.2, 4.0]))
    points_cam = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1.5, 1.5, 200),
                                  rng.uniform(2, 6, 200)])
    points_world = truth.inverse().transform(points_cam)
    pixels = camera.project(points_cam) + rng.normal(0, 0.5, (200, 2))
    outliers = rng.random(200) < outlier_ratio
    pixels[outliers] = rng.uniform([0, 0], [640, 480], (outliers.sum(), 2))
    estimate = plugin.solve(pixels, points_world, camera)
    assert estimate is not None, "no pose from 200 matches with 30% outliers"
    assert estimate.inlier_mask.shape == (200,) and estimate.inlier_mask.dtype == bool
    assert np.linalg.norm(estimate.cam_from_world.center - truth.center) < 0.05
    assert rotation_error_deg(estimate.cam_from_world, truth) < 0.5
    assert estimate.inlier_mask[~outliers].mean() > 0.9
    assert plugin.solve(pixels[:2], points_world[:2], camera) is None, "2 points define no pose"
    return estimate


def check_segmenter(
    plugin: Segmenter, image: np.ndarray | None = None, name: str | None = None
) -> np.ndarray:
    """Labels are (H, W) integers of the image's size, repeatable. Segmenters that read
    labels from files pass the ``image`` their files describe and, when they find the files
    by image name, its record ``name`` (then ``segment_named`` is checked)."""
    image = textured_image() if image is None else image

    def segment() -> np.ndarray:
        return plugin.segment(image) if name is None else plugin.segment_named(name, image)

    labels = segment()
    assert labels.shape == image.shape[:2], f"labels {labels.shape} for image {image.shape}"
    assert labels.dtype.kind in "iu", f"labels must be integers, got {labels.dtype}"
    np.testing.assert_array_equal(labels, segment(), "segmentation not repeatable")
    return labels


def filter_test_context(num: int = 200, seed: int = 0) -> FilterContext:
    """Matches of a camera looking at points in front of it, with every standard attribute."""
    rng = np.random.default_rng(seed)
    camera = Camera("PINHOLE", 640, 480, (500.0, 500.0, 320.0, 240.0))
    pose = Pose(np.eye(3), np.zeros(3))
    points_cam = np.column_stack([rng.uniform(-2, 2, num), rng.uniform(-1.5, 1.5, num),
                                  rng.uniform(2, 6, num)])
    keypoints = camera.project(points_cam) + rng.normal(0, 1.0, (num, 2))
    to_camera = -points_cam / np.linalg.norm(points_cam, axis=1, keepdims=True)
    labels = rng.integers(0, 11, num)  # static Cityscapes classes: road .. sky
    attributes = {
        "max_distance": np.linalg.norm(points_cam, axis=1) * 1.5,
        "mean_direction": to_camera,
        "cone_aperture_deg": np.full(num, 40.0),
        "track_length": np.full(num, 3, np.int64),
        "reprojection_error_px": np.full(num, 0.5),
        "semantic_label": labels,
        "semantic_vote_share": np.ones(num),
    }
    return FilterContext(camera=camera, cam_from_world=pose, points3d=points_cam,
                         point_attributes=attributes, keypoints=keypoints.astype(np.float32),
                         query_labels=labels.copy())


def check_observation_filter(plugin: ObservationFilter) -> np.ndarray:
    """A boolean mask, one per row; an agreeing context keeps most rows; empty stays empty."""
    assert plugin.applies_to in ("points", "matches"), plugin.applies_to
    context = filter_test_context()
    if plugin.applies_to == "points":
        context.keypoints = context.query_labels = None
    mask = plugin.select(context)
    assert mask.dtype == bool and mask.shape == (len(context.points3d),)
    assert mask.mean() > 0.9, "a context built to satisfy every constraint must mostly pass"
    for name in plugin.required_attributes:
        assert name in context.point_attributes, f"unknown required attribute {name!r}"
    empty = filter_test_context(num=0)
    if plugin.applies_to == "points":
        empty.keypoints = empty.query_labels = None
    assert plugin.select(empty).shape == (0,)
    return mask


def check_plugin(plugin: Plugin) -> None:
    """Run the contract of the plugin's kind."""
    if isinstance(plugin, LocalFeature):
        check_local_feature(plugin)
    elif isinstance(plugin, Matcher):
        from rlocs_core.registry import default_registry

        sift = default_registry().create("local_feature", "sift", {})
        check_matcher(plugin, check_local_feature(sift))
    elif isinstance(plugin, GlobalDescriptor) and not plugin.describes_pixels:
        raise TypeError(
            f"global_descriptor {plugin.name!r} looks descriptors up by image name "
            "(describes_pixels = False), so its contract needs names it holds: call "
            "rlocs_core.testing.check_named_global_descriptor(plugin, names)"
        )
    elif isinstance(plugin, GlobalDescriptor):
        check_global_descriptor(plugin)
    elif isinstance(plugin, PoseSolver):
        check_pose_solver(plugin)
    elif isinstance(plugin, Segmenter):
        check_segmenter(plugin)
    elif isinstance(plugin, ObservationFilter):
        check_observation_filter(plugin)
    else:
        raise TypeError(f"no contract for plugins of kind {plugin.kind!r} yet")
