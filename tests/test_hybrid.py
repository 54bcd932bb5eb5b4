"""Hybrid local features: descriptor layout, per-part matching, recipe checks, end to end."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from rlocs_core.errors import RecipeError
from rlocs_core.features import Features
from rlocs_core.io.sessions import read_session, read_session_image
from rlocs_core.localization import Localizer
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.testing import textured_image
from rlocs_plugins.hybrid import HybridFeature, HybridFeatureLayout, HybridMatcher
from rlocs_plugins.mnn_matcher import MutualNearestNeighbourMatcher
from rlocs_plugins.sift import OpenCVSift
from tests.conftest import REPO

HYBRID_RECIPE = REPO / "recipes" / "hybrid-r2d2-sift.yaml"
TWO_SIFTS = HybridFeature.contract_params()


def _two_sifts_recipe(directory, matcher: dict | None = None):
    """The default recipe with the contract's two SIFTs as a hybrid (cheap, any two do)."""
    path = directory / "two-sifts.yaml"
    path.write_text(yaml.safe_dump({
        "extends": str(REPO / "recipes" / "default.yaml"), "name": "two-sifts",
        "local_feature": {"plugin": "hybrid", "params": TWO_SIFTS},
        "matcher": matcher or {"plugin": "hybrid", "params": HybridMatcher.contract_params()},
    }))
    return path


def _random_features(rng: np.random.Generator, n: int, dim: int) -> Features:
    descriptors = rng.normal(size=(n, dim)).astype(np.float32)
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    return Features(rng.uniform(0, 100, (n, 2)).astype(np.float32),
                    rng.uniform(size=n).astype(np.float32), descriptors, image_size=(100, 80))


def test_layout_joins_and_splits_back_exactly():
    rng = np.random.default_rng(0)
    parts = [_random_features(rng, 30, 128), _random_features(rng, 20, 256)]
    layout = HybridFeatureLayout([128, 256])
    hybrid = layout.join(parts)
    assert hybrid.dimension == 128 + 256 + 4 and hybrid.image_size == (100, 80)
    assert HybridFeatureLayout.of(hybrid, 2).dims == [128, 256]
    np.testing.assert_array_equal(layout.part_of(hybrid), [0] * 30 + [1] * 20)
    for index, part in enumerate(parts):
        rows, own = layout.split(hybrid, index)
        np.testing.assert_array_equal(own.descriptors, part.descriptors)
        np.testing.assert_array_equal(own.keypoints, part.keypoints)
        np.testing.assert_array_equal(hybrid.keypoints[rows], part.keypoints)


def test_layout_keeps_distances_within_a_part_and_separates_parts():
    rng = np.random.default_rng(1)
    parts = [_random_features(rng, 10, 64), _random_features(rng, 10, 64)]
    hybrid = HybridFeatureLayout([64, 64]).join(parts).descriptors
    own = parts[0].descriptors
    np.testing.assert_allclose(np.linalg.norm(hybrid[0] - hybrid[1:10], axis=1),
                               np.linalg.norm(own[0] - own[1:], axis=1), rtol=1e-6)
    across = np.linalg.norm(hybrid[:10, None] - hybrid[None, 10:], axis=2)
    # sqrt(|a|² + |b|² + 2): the blocks and the one-hot columns both differ.
    np.testing.assert_allclose(across, 2.0, rtol=1e-6)


def test_layout_refuses_features_of_another_shape():
    features = _random_features(np.random.default_rng(2), 5, 128)
    with pytest.raises(ValueError, match="not hold a layout of 2 parts"):
        HybridFeatureLayout.of(features, 2)


def test_matcher_matches_each_part_with_its_own_matcher_only():
    feature = HybridFeature(HybridFeature.Params.model_validate(TWO_SIFTS))
    matcher = HybridMatcher(HybridMatcher.Params.model_validate(HybridMatcher.contract_params()))
    image, shifted = textured_image(0), np.roll(textured_image(0), 7, axis=1)
    a, b = feature.extract(image), feature.extract(shifted)
    matches = matcher.match(a, b)
    layout_a, layout_b = HybridFeatureLayout.of(a, 2), HybridFeatureLayout.of(b, 2)
    np.testing.assert_array_equal(layout_a.part_of(a)[matches.indices[:, 0]],
                                  layout_b.part_of(b)[matches.indices[:, 1]])
    expected = 0
    for index, part in enumerate(feature.parts):
        alone = MutualNearestNeighbourMatcher().match(part.extract(image), part.extract(shifted))
        rows_a, _ = layout_a.split(a, index)
        np.testing.assert_array_equal(np.sort(rows_a[alone.indices[:, 0]]), np.sort(
            matches.indices[layout_a.part_of(a)[matches.indices[:, 0]] == index, 0]))
        expected += len(alone)
    assert len(matches) == expected > 100


def test_parts_are_validated_with_their_own_params():
    params = HybridFeature.Params.model_validate(TWO_SIFTS)
    assert params.features[1].params == {
        **OpenCVSift.Params().model_dump(mode="json"), "max_keypoints": 256, "root_sift": False}
    with pytest.raises(ValueError, match="itself a hybrid"):
        HybridFeature.Params.model_validate(
            {"features": [{"plugin": "hybrid"}, {"plugin": "sift"}]})
    with pytest.raises(ValueError, match="unknown local_feature plugin 'nope'"):
        HybridFeature.Params.model_validate({"features": [{"plugin": "nope"}, {"plugin": "sift"}]})


def test_recipe_check_names_what_does_not_fit(tmp_path):
    def recipe(matchers: str) -> str:
        path = tmp_path / "r.yaml"
        path.write_text(f"extends: {HYBRID_RECIPE}\nname: x\nmatcher:\n  plugin: hybrid\n"
                        f"  params:\n    matchers: {matchers}\n")
        return str(path)

    with pytest.raises(RecipeError, match=r"lists 3 matchers for the 2 features"):
        load_recipe(recipe("[{plugin: mnn}, {plugin: mnn}, {plugin: mnn}]"))
    with pytest.raises(RecipeError, match=r"matchers\[1\].*'lightglue'.*'aliked'.*'sift'"):
        load_recipe(recipe("[{plugin: mnn}, {plugin: lightglue}]"))
    with pytest.raises(RecipeError, match=r"matcher\.plugin: 'hybrid' matches only.*'hybrid'"):
        sift_with_hybrid_matcher = tmp_path / "sift.yaml"
        sift_with_hybrid_matcher.write_text(yaml.safe_dump({
            "extends": str(REPO / "recipes" / "default.yaml"), "name": "x",
            "matcher": {"plugin": "hybrid", "params": HybridMatcher.contract_params()}}))
        load_recipe(sift_with_hybrid_matcher)


def test_set_reaches_into_the_parts():
    recipe = load_recipe(HYBRID_RECIPE, ["local_feature.params.features.0.params.max_size=640"])
    assert recipe.local_feature.params["features"][0]["params"]["max_size"] == 640
    with pytest.raises(RecipeError, match="not an index of a list of 2"):
        load_recipe(HYBRID_RECIPE, ["local_feature.params.features.5.params.max_size=640"])


def test_hybrid_map_pools_both_parts(small_scene, tmp_path):
    """SIFT + RootSIFT SIFT on the synthetic street: the map holds points of both parts and
    the query pose rests on inliers of both."""
    recipe = load_recipe(_two_sifts_recipe(tmp_path))
    build_map(recipe, small_scene / "mapping", tmp_path / "map", None, show_progress=False)
    scene_map = load_map(tmp_path / "map")
    for image in scene_map.images:
        features = scene_map.features[image.name]
        parts = HybridFeatureLayout.of(features, 2).part_of(features)
        observed = parts[scene_map.point_ids[image.name] >= 0]
        assert np.bincount(observed, minlength=2).min() > 20
    localizer = Localizer(scene_map, recipe)
    query = read_session(small_scene / "query_day", require_poses=False).images[0]
    result = localizer.localize_file(query)
    assert result.localized
    winner = next(c for c in result.candidates if c.fit is not None)
    inliers = winner.fit.correspondences.keypoints[winner.fit.inlier_mask]
    query_features = localizer.components.local_feature.extract(read_session_image(query))
    parts = HybridFeatureLayout.of(query_features, 2).part_of(query_features)
    assert np.bincount(parts[inliers], minlength=2).min() > 5
