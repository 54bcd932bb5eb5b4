"""Escalation: the darkness/noise trigger, the conditioned feature's validation and
the steps each query records in queries.json."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rlocs_core.config.settings import ConditioningSettings
from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session
from rlocs_core.localization import Localizer
from rlocs_core.localization.conditioning import needs_conditioning, query_statistics
from rlocs_core.localization.escalation import conditioned_feature
from rlocs_core.localization.records import (
    Candidate,
    Correspondences,
    Failure,
    PoseFit,
    Uncertainty,
)
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import DEFAULT_RECIPE, REPO

NO_ESCALATION = ["localization.escalation.enabled=false"]


def day_image(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A textured, well exposed RGB image: blurred random blobs and hard edges, no noise."""
    blobs = cv2.GaussianBlur(rng.uniform(0, 255, (size, size)).astype(np.float32), (0, 0), 4)
    blobs = (blobs - blobs.min()) / np.ptp(blobs) * 160 + 50
    blobs[:, size // 2:] += 30  # an edge
    grey = np.clip(blobs, 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def noisy(image: np.ndarray, gain: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    grey = image[..., 0].astype(np.float32) * gain + rng.normal(0, sigma, image.shape[:2])
    return np.repeat(np.clip(np.round(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def test_a_dark_noisy_image_is_conditioned_and_a_day_image_is_not():
    rng = np.random.default_rng(0)
    day = day_image(rng)
    settings = ConditioningSettings(enabled=True)
    day_stats = query_statistics(day)
    assert day_stats.luminance > 60 and day_stats.noise < 1.5
    assert not needs_conditioning(day_stats, settings)
    night = noisy(day, 0.08, 6.0, rng)
    night_stats = query_statistics(night)
    assert night_stats.luminance <= settings.max_luminance
    assert needs_conditioning(night_stats, settings)


def test_the_noise_estimate_reads_the_noise_under_the_texture():
    rng = np.random.default_rng(1)
    for sigma in (3.0, 8.0):
        estimate = query_statistics(noisy(day_image(rng), 1.0, sigma, rng)).noise
        assert estimate == pytest.approx(sigma, rel=0.2)
    # Bright but noisy is conditioned too, by the noise alone.
    bright_noisy = query_statistics(noisy(day_image(rng), 1.0, 8.0, rng))
    assert needs_conditioning(bright_noisy, ConditioningSettings(enabled=True))


def test_the_conditioned_feature_is_the_recipes_plugin_with_night_params():
    recipe = load_recipe(DEFAULT_RECIPE)
    feature = conditioned_feature(recipe)
    assert type(feature).__name__ == "OpenCVSift"
    assert feature.params.clahe and feature.params.max_keypoints == 8192
    # What makes descriptors comparable with the map's stays the recipe's.
    assert feature.params.root_sift == recipe.local_feature.params["root_sift"]
    assert conditioned_feature(load_recipe(DEFAULT_RECIPE, NO_ESCALATION)) is None
    assert conditioned_feature(load_recipe(
        DEFAULT_RECIPE, ["localization.escalation.conditioning.enabled=false"])) is None


def test_a_local_feature_without_conditioning_params_is_not_conditioned():
    # aliked extends default.yaml, whose conditioning params are SIFT's only.
    recipe = load_recipe(REPO / "recipes" / "aliked.yaml")
    assert recipe.localization.escalation.conditioning.enabled
    assert conditioned_feature(recipe) is None


def test_conditioning_params_for_an_unknown_plugin_are_refused():
    recipe = load_recipe(DEFAULT_RECIPE,
                         ["localization.escalation.conditioning.params.sfit={clahe: true}"])
    with pytest.raises(InputError, match=r"conditioning\.params\.sfit: unknown local_feature "
                                         r"plugin 'sfit'"):
        conditioned_feature(recipe)


def test_the_paper_ablation_rows_do_not_escalate():
    for name in ("coarse-pooled", "coarse-dbscan", "coarse-full", "oc-geometric",
                 "retrieval-densevlad", "retrieval-resnet-gem-whiten"):
        assert not load_recipe(REPO / "recipes" / f"{name}.yaml").localization.escalation.enabled


def first_day_query(small_scene) -> tuple[str, np.ndarray, Camera]:
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    return image.name, read_image(image.path), image.camera


def test_a_clean_query_takes_the_plain_path_with_the_same_pose(small_scene, small_map):
    scene_map = load_map(small_map)
    name, pixels, camera = first_day_query(small_scene)
    plain = Localizer(scene_map, load_recipe(DEFAULT_RECIPE, NO_ESCALATION)).localize(
        name, pixels, camera)
    escalating = Localizer(scene_map, load_recipe(DEFAULT_RECIPE)).localize(name, pixels, camera)
    assert plain.localized and escalating.escalation == []
    assert escalating.to_json()["escalation"] == []
    assert np.array_equal(plain.cam_from_world.rotation, escalating.cam_from_world.rotation)
    assert np.array_equal(plain.cam_from_world.translation, escalating.cam_from_world.translation)


def test_queries_json_records_each_step_a_failing_query_took(small_scene, small_map):
    localizer = Localizer(load_map(small_map), load_recipe(DEFAULT_RECIPE))
    name, pixels, camera = first_day_query(small_scene)
    static = np.random.default_rng(2).integers(0, 256, pixels.shape, dtype=np.uint8)
    record = localizer.localize(name, static, camera).to_json()
    # Pure noise: conditioned by its noise, then more candidates; nothing to grow, no pose.
    assert record["escalation"] == ["conditioned", "more_candidates"]
    assert not record["localized"]
    assert len(record["candidates"]) == len(localizer.map.images)  # 8 < top_k 10
    assert record["seconds"]["more_candidates"] > 0.0


class _Basins:
    """A refiner whose guided matching converges, from any pose, to the nearest of given
    poses with its inliers: the growth logic under test sees only what guided matching
    returns, and the poses of a real map that converge apart are a matter of scene luck."""

    def __init__(self, basins: list[tuple[Pose, int]]):
        self.basins = basins

    def guided_fit(self, query, pose, index):
        target, inliers = min(self.basins,
                              key=lambda basin: np.linalg.norm(basin[0].center - pose.center))
        return _fit(target, inliers)

    def uncertainty(self, query, fit):
        return Uncertainty(0.01, 0.1, 0.0, 24)


class _Query:
    """The query as growth passes it on: seen through the fit's camera, here none."""

    def with_camera(self, camera):
        return self


def _fit(pose: Pose, inliers: int) -> PoseFit:
    correspondences = Correspondences(np.arange(inliers), np.arange(inliers))
    return PoseFit(pose, correspondences, np.ones(inliers, bool))


def _seed(name: str, pose: Pose, inliers: int) -> Candidate:
    return Candidate(name, 0, 1.0, fit=_fit(pose, inliers))


@pytest.mark.parametrize(("rival_at_m", "rival_inliers", "rival_seeds", "grown"), [
    (4.9, 80, 2, False),  # a rival converges 4.9 m away with 80 of 90 inliers: ambiguous
    (4.9, 40, 2, True),  # with 40, under rival_ratio (0.8) of 90: the first pose stands
    (0.2, 80, 2, True),  # the rival converges where the first did
    (4.9, 8, 2, True),  # the rival does not reach min_inliers: no evidence against
    (4.9, 80, 0, True),  # rivals off
])
def test_a_grown_pose_with_a_rival_seed_converging_elsewhere_is_refused(
        small_map, rival_at_m, rival_inliers, rival_seeds, grown):
    recipe = load_recipe(DEFAULT_RECIPE,
                         [f"localization.escalation.grow.rival_seeds={rival_seeds}"])
    escalation = Localizer(load_map(small_map), recipe).escalation
    first = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.zeros(3))
    rival = Pose.from_quaternion(np.array([1.0, 0, 0, 0]), np.array([rival_at_m, 0, 0]))
    escalation.refiner = _Basins([(first, 90), (rival, rival_inliers)])
    seeds = [_seed("a.png", first, 9), _seed("b.png", rival, 7)]
    fit = escalation._grow(_Query(), seeds)
    if grown:
        assert isinstance(fit, PoseFit) and fit.cam_from_world is first
    else:
        assert fit is Failure.AMBIGUOUS
