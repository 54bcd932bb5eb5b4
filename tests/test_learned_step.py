"""Escalation's last step: a map holds a learned local feature's part beside SIFT,
and a query no SIFT step localized is localized again on it. Where the learned feature's
weights are not installed the map is built without the part and the step is skipped, saying
so. The recipe validation of the step and the storage of the part are checked here too."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError, RecipeError
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization import Localizer
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import LEARNED_PART, load_map
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import DEFAULT_RECIPE, LEARNED_CPU, REPO, SHARED

ALIKED_WEIGHTS = SHARED / "weights" / "aliked"
# Every query conditioned, with too few SIFT keypoints for any candidate to reach 12 inliers:
# SIFT's steps all fail, and the map stays comparable (conditioning changes detection only).
SIFT_FAILS = ["localization.escalation.conditioning.max_luminance=255",
              "localization.escalation.conditioning.params.sift={max_keypoints: 8}"]
SKIPPED = "localization.escalation.learned is skipped"


@pytest.fixture
def no_weights(tmp_path, monkeypatch):
    """Neither $RLOCS_WEIGHTS nor the torch hub cache holds any weights."""
    monkeypatch.setenv("RLOCS_WEIGHTS", str(tmp_path / "no-weights"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch-home"))


@pytest.fixture
def with_weights(monkeypatch):
    monkeypatch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))


def test_the_map_stores_the_learned_part_beside_the_first(learned_small_map):
    scene_map = load_map(learned_small_map)
    part = scene_map.learned
    assert part is not None
    assert (learned_small_map / LEARNED_PART / "rlocs" / "manifest.json").is_file()
    assert scene_map.manifest.local_feature.plugin == "sift"
    assert part.manifest.local_feature.plugin == "aliked"
    assert part.manifest.local_feature.params["max_keypoints"] == 1024
    # One set of images and global descriptors serves both parts (and one retriever).
    assert part.images is scene_map.images
    assert part.global_descriptors is scene_map.global_descriptors
    assert len(part.points3d) > 100
    assert part.learned is None


def test_a_query_sift_cannot_localize_is_localized_by_the_learned_step(
        small_scene, learned_small_map, with_weights):
    localizer = Localizer(load_map(learned_small_map),
                          load_recipe(DEFAULT_RECIPE, [*LEARNED_CPU, *SIFT_FAILS]))
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    result = localizer.localize_file(image)
    assert result.escalation[:3] == ["conditioned", "more_candidates", "learned"]
    assert result.localized and result.seconds["learned"] > 0.0
    truth = read_trajectories(small_scene / "ground_truth" / "query_day" / "trajectories.txt")
    error = np.linalg.norm(result.cam_from_world.center - truth[image.key].center)
    assert error < 0.05, error
    # The pose and its inliers are the learned part's: more than SIFT's 8 keypoints hold.
    assert result.num_inliers >= 12 and result.confidence is not None
    # A query SIFT localizes never reaches the step.
    plain = Localizer(load_map(learned_small_map), load_recipe(DEFAULT_RECIPE, LEARNED_CPU))
    assert "learned" not in plain.localize_file(image).escalation


def test_a_learned_attempt_that_fails_keeps_the_first_attempts_record(
        small_scene, learned_small_map, with_weights):
    localizer = Localizer(load_map(learned_small_map),
                          load_recipe(DEFAULT_RECIPE, [*LEARNED_CPU, *SIFT_FAILS]))
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    static = np.random.default_rng(4).integers(0, 256, read_image(image.path).shape, np.uint8)
    record = localizer.localize(image.name, static, image.camera).to_json()
    assert not record["localized"]
    assert record["escalation"] == ["conditioned", "more_candidates", "learned"]
    assert record["seconds"]["learned"] > 0.0


def test_without_the_weights_the_map_has_no_learned_part_and_says_so(small_scene, tmp_path,
                                                                      no_weights):
    with pytest.warns(UserWarning, match=f"{SKIPPED}: weights file aliked-n16.pth not found"):
        scene_map, _ = build_map(load_recipe(DEFAULT_RECIPE), small_scene / "mapping",
                                 tmp_path / "map", None, show_progress=False)
    assert scene_map.learned is None and not (tmp_path / "map" / LEARNED_PART).exists()
    assert load_map(tmp_path / "map").learned is None


def test_a_map_without_the_part_is_localized_without_the_step(small_scene, small_map,
                                                              with_weights):
    if not ALIKED_WEIGHTS.is_dir():
        pytest.skip("../shared/weights is absent: ALIKED's weights come with ../shared")
    scene_map = load_map(small_map)
    if scene_map.learned is not None:
        pytest.skip("this machine's torch hub cache holds ALIKED: small_map has the part")
    with pytest.warns(UserWarning, match=f"{SKIPPED}: the map has no learned part"):
        localizer = Localizer(scene_map, load_recipe(DEFAULT_RECIPE, SIFT_FAILS))
    assert localizer.learned is None
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    assert "learned" not in localizer.localize_file(image).escalation


def test_weights_missing_at_localization_skip_the_step_too(learned_small_map, no_weights):
    with pytest.warns(UserWarning, match=SKIPPED):
        localizer = Localizer(load_map(learned_small_map), load_recipe(DEFAULT_RECIPE, LEARNED_CPU))
    assert localizer.learned is None


def test_repeated_localizers_give_the_warning_once(learned_small_map, no_weights):
    recipe = load_recipe(DEFAULT_RECIPE, LEARNED_CPU)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        for _ in range(3):
            Localizer(load_map(learned_small_map), recipe)
    assert sum(SKIPPED in str(w.message) for w in caught) == 1


def test_a_learned_part_built_with_other_params_is_refused(learned_small_map, with_weights):
    recipe = load_recipe(DEFAULT_RECIPE)  # max_keypoints 4096, the map's part 1024
    with pytest.raises(InputError, match=r"the map's learned part .*local_feature aliked"):
        Localizer(load_map(learned_small_map), recipe)


def test_a_damaged_learned_part_is_named(learned_small_map, tmp_path):
    copy = tmp_path / "map"
    shutil.copytree(learned_small_map, copy)
    (copy / LEARNED_PART / "rlocs" / "tracks.npy").unlink()
    with pytest.raises(InputError, match=r"learned/rlocs/tracks\.npy is missing; rebuild"):
        load_map(copy)


def test_the_learned_step_recipe_localizes_from_the_candidates_reached():
    recipe = load_recipe(DEFAULT_RECIPE)
    learned = recipe.learned_step()
    assert learned.local_feature.plugin == "aliked" and learned.matcher.plugin == "mnn"
    assert learned.localization.retrieval_top_k == 10  # more_candidates' top_k
    escalation = learned.localization.escalation
    assert escalation.grow.enabled
    assert not (escalation.conditioning.enabled or escalation.more_candidates.enabled
                or escalation.learned.enabled)
    assert learned.learned_step() is None
    assert load_recipe(DEFAULT_RECIPE, ["localization.escalation.enabled=false"]
                       ).learned_step() is None
    # Its own bar, not the first feature's.
    assert (recipe.localization.min_confidence, learned.localization.min_confidence) == (
        0.66, 0.2)
    assert load_recipe(DEFAULT_RECIPE, ["localization.escalation.learned.min_confidence=null"]
                       ).learned_step().localization.min_confidence is None


def test_recipes_of_a_learned_feature_measure_it_alone():
    for name in ("aliked", "aliked-lightglue", "r2d2", "disk", "hybrid-r2d2-sift"):
        assert load_recipe(REPO / "recipes" / f"{name}.yaml").learned_step() is None, name


def test_a_learned_step_with_the_recipes_own_feature_is_refused():
    with pytest.raises(RecipeError, match=r"localization\.escalation\.learned\.local_feature"
                                          r"\.plugin: aliked is the recipe's own"):
        load_recipe(REPO / "recipes" / "aliked.yaml",
                    ["localization.escalation.learned.enabled=true"])


def test_the_learned_steps_components_are_validated_by_their_plugins():
    with pytest.raises(RecipeError, match=r"localization\.escalation\.learned\.local_feature"
                                          r"\.params"):
        load_recipe(DEFAULT_RECIPE,
                    ["localization.escalation.learned.local_feature.params.max_keypoints=-1"])
    with pytest.raises(RecipeError, match="needs both `local_feature` and `matcher`"):
        load_recipe(DEFAULT_RECIPE, ["localization.escalation.learned.matcher=null"])


def test_the_cli_prints_the_skip_as_one_warning_line(small_scene, small_map, tmp_path,
                                                     no_weights, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("default")  # the suite ignores this warning elsewhere
        assert main(["--quiet", "localize", "--map", str(small_map), "--query",
                     str(small_scene / "query_day"), "--out", str(tmp_path / "out")]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert [line for line in lines if SKIPPED in line] == [
        line for line in lines if line.startswith(
            f"rlocs: warning: LearnedStepSkipped: {SKIPPED}: weights file aliked-n16.pth "
            "not found")]
    assert len([line for line in lines if SKIPPED in line]) == 1
    assert not any("warnings.warn" in line for line in lines)
