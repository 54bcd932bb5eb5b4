"""LightGlue for ALIKED: strict loading of the shared checkpoint, matching under a known
homography, the recipe check of matcher and feature, and ``Features.image_size`` end to end.
Real weights come from ../shared/weights (skipped where absent)."""

import cv2
import numpy as np
import pytest
import torch

from rlocs_core.errors import InputError, RecipeError
from rlocs_core.execution.executor import Executor
from rlocs_core.features import Features
from rlocs_core.io.sessions import read_session
from rlocs_core.mapping.extraction import extract_features
from rlocs_core.maps.feature_cache import FeatureCache
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.testing import contract_instance
from rlocs_plugins.kornia_features import Aliked
from rlocs_plugins.lightglue import LightGlueAliked
from tests.conftest import REPO, SHARED, STRECHA

WEIGHTS = SHARED / "weights"
CHECKPOINT = WEIGHTS / "lightglue" / "aliked_lightglue.pth"
NO_WEIGHTS = f"{WEIGHTS} is absent: the pretrained weights come with ../shared (see README)"
FOUNTAIN_IMAGE = STRECHA / "fountain-P11" / "mapping" / "sensors" / "records_data" / "0000.jpg"


@pytest.fixture(scope="module")
def lightglue() -> LightGlueAliked:
    if not CHECKPOINT.is_file():
        pytest.skip(NO_WEIGHTS)
    return LightGlueAliked(LightGlueAliked.Params(weights=str(CHECKPOINT), device="cpu"))


@pytest.fixture(scope="module")
def aliked() -> Aliked:
    path = WEIGHTS / "aliked" / "aliked-n16.pth"
    if not path.is_file():
        pytest.skip(NO_WEIGHTS)
    return Aliked(Aliked.Params(weights=str(path), device="cpu", max_keypoints=1024))


def test_the_shared_checkpoint_loads_strictly(lightglue):
    assert not lightglue.network.training
    assert lightglue.weights_identity() == LightGlueAliked.weights_files[0].sha256


def test_a_mismatched_state_dict_is_an_input_error(lightglue, tmp_path):
    state = lightglue.network.state_dict()
    state.pop("posenc.Wr.weight")
    path = tmp_path / "my_lightglue.pth"
    torch.save(state, path)
    with pytest.raises(InputError, match=r"my_lightglue\.pth.*missing \(posenc\.Wr\.weight"):
        LightGlueAliked(LightGlueAliked.Params(weights=str(path), device="cpu"))


def _warped_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fountain-P11 image at 480 px, a perspective warp of it, and the homography."""
    if not FOUNTAIN_IMAGE.is_file():
        pytest.skip(f"{FOUNTAIN_IMAGE} is absent: the Strecha scenes come with ../shared")
    image = cv2.cvtColor(cv2.imread(str(FOUNTAIN_IMAGE)), cv2.COLOR_BGR2RGB)
    image = cv2.resize(image, (480, 320), interpolation=cv2.INTER_AREA)
    corners = np.float32([[0, 0], [480, 0], [480, 320], [0, 320]])
    moved = corners + np.float32([[30, 20], [-25, 10], [-40, -15], [15, -25]])
    homography = cv2.getPerspectiveTransform(corners, moved)
    return image, cv2.warpPerspective(image, homography, (480, 320)), homography


def _colmap_warp(points: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """Apply an OpenCV (pixel centres at integers) homography to COLMAP-convention points."""
    warped = cv2.perspectiveTransform((points - 0.5).reshape(-1, 1, 2).astype(np.float64),
                                      homography)
    return warped.reshape(-1, 2) + 0.5


def test_matches_agree_with_a_known_homography(lightglue, aliked):
    image, warped, homography = _warped_pair()
    first = aliked.extract(image).with_image_size(480, 320)
    second = aliked.extract(warped).with_image_size(480, 320)
    matches = lightglue.match(first, second)
    assert matches.indices.dtype == np.int64 and matches.scores.shape == (len(matches),)
    assert len(matches) > 100
    expected = _colmap_warp(first.keypoints[matches.indices[:, 0]], homography)
    errors = np.linalg.norm(expected - second.keypoints[matches.indices[:, 1]], axis=1)
    assert (errors < 3.0).mean() > 0.8


def test_features_without_image_size_are_refused(lightglue):
    features = Features(np.ones((3, 2), np.float32), np.ones(3, np.float32),
                        np.ones((3, 128), np.float32))
    with pytest.raises(ValueError, match="image_size"):
        lightglue.match(features, features)


def test_recipe_check_rejects_lightglue_with_sift(tmp_path):
    recipe = tmp_path / "sift-lightglue.yaml"
    recipe.write_text(f"extends: {REPO / 'recipes' / 'default.yaml'}\nname: x\n"
                      "matcher:\n  plugin: lightglue\n")
    with pytest.raises(RecipeError, match=r"matcher\.plugin: 'lightglue'.*'aliked'.*'sift'"):
        load_recipe(recipe)


def test_the_lightglue_recipe_changes_only_the_matcher():
    aliked = load_recipe(REPO / "recipes" / "aliked.yaml").model_dump()
    lightglue = load_recipe(REPO / "recipes" / "aliked-lightglue.yaml").model_dump()
    different = {key for key in aliked if aliked[key] != lightglue[key]}
    assert different <= {"name", "description", "matcher", "localization"}
    assert lightglue["matcher"]["plugin"] == "lightglue"


def test_the_contract_runs_on_aliked(monkeypatch, tmp_path):
    # Without ALIKED's weights the matcher's contract skips, naming the feature it needs.
    monkeypatch.setenv("RLOCS_WEIGHTS", str(tmp_path))
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    reason = contract_instance(LightGlueAliked)
    assert isinstance(reason, str) and "local_feature 'aliked'" in reason


def test_the_contract_passes_on_aliked(monkeypatch):
    if not WEIGHTS.is_dir():
        pytest.skip(NO_WEIGHTS)
    from rlocs_core.testing import check_plugin

    monkeypatch.setenv("RLOCS_WEIGHTS", str(WEIGHTS))
    plugin = contract_instance(LightGlueAliked)
    assert isinstance(plugin, LightGlueAliked)
    check_plugin(plugin)


def test_image_size_survives_subset_and_the_cache(small_scene, tmp_path):
    session = read_session(small_scene / "mapping", require_poses=False)
    sift = default_registry().create("local_feature", "sift", {})
    cache = FeatureCache(tmp_path, {"plugin": "sift"})
    executor = Executor(1, show_progress=False)
    for attempt in ("extracted", "cached"):
        features = extract_features(session.images[:2], sift, cache, executor)
        for image in session.images[:2]:
            size = (image.camera.width, image.camera.height)
            assert features[image.name].image_size == size, attempt
            assert features[image.name].subset(np.arange(3)).image_size == size


def test_a_loaded_map_has_image_sizes_from_its_cameras(small_map):
    scene_map = load_map(small_map)
    for image in scene_map.images:
        size = (image.camera.width, image.camera.height)
        assert scene_map.features[image.name].image_size == size


def test_lightglue_is_registered():
    info = default_registry().get("matcher", "lightglue")
    assert info.cls is LightGlueAliked and info.cls.accepts_features == ("aliked",)
