from pathlib import Path

import pytest
import yaml

from rlocs_core.config.recipe import snapshot_to_yaml
from rlocs_core.errors import RecipeError
from rlocs_core.registry.recipes import load_recipe, recipe_snapshot

from .conftest import DEFAULT_RECIPE, REPO


def write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def test_default_recipe_loads_with_plugin_defaults_filled_in():
    recipe = load_recipe(DEFAULT_RECIPE)
    assert recipe.local_feature.plugin == "sift"
    assert recipe.local_feature.params["contrast_threshold"] == 0.04  # a default, not in the file
    assert recipe.evaluation.thresholds == [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)]


@pytest.mark.parametrize("path", sorted((REPO / "recipes").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_recipe_is_valid(path):
    load_recipe(path)


def test_extends_merges_and_a_new_plugin_drops_old_params(tmp_path):
    child = write(tmp_path / "child.yaml", {
        "extends": str(DEFAULT_RECIPE),
        "name": "child",
        "localization": {"retrieval_top_k": 7},
        "pose_solver": {"plugin": "opencv_ransac"},
        "matcher": {"params": {"ratio_threshold": 0.9}},
    })
    recipe = load_recipe(child)
    assert recipe.name == "child"
    assert recipe.localization.retrieval_top_k == 7
    assert recipe.localization.min_inliers == 12  # inherited
    assert recipe.pose_solver.plugin == "opencv_ransac"
    assert recipe.pose_solver.params["method"] == "sqpnp"
    assert recipe.matcher.params == {"ratio_threshold": 0.9, "mutual": True, "max_distance": None}


def test_overrides_apply_last():
    recipe = load_recipe(DEFAULT_RECIPE, ["localization.retrieval_top_k=9",
                                          "local_feature.params.max_keypoints=100"])
    assert recipe.localization.retrieval_top_k == 9
    assert recipe.local_feature.params["max_keypoints"] == 100


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"localization": {"retrieval_topk": 3}},
         r"localization\.retrieval_topk: Extra inputs are not permitted; allowed keys here: "
         r"retrieval_top_k"),
        ({"localization": {"retrieval_top_k": 0}},
         r"localization\.retrieval_top_k: Input should be greater than 0 \(got 0\)"),
        ({"mapping": {"pairs": {"method": "random"}}},
         r"mapping\.pairs\.method: Input should be 'retrieval' or 'pose_proximity'"),
        ({"matcher": {"plugin": "superglue"}},
         r"matcher\.plugin: unknown matcher plugin 'superglue'; "
         r"installed matcher plugins: hybrid, lightglue, mnn"),
        ({"local_feature": {"params": {"max_keypoints": -5}}},
         r"local_feature\.params: max_keypoints: Input should be greater than or equal to 1"),
        ({"local_feature": {"params": {"max_kps": 5}}},
         r"local_feature\.params: max_kps: Extra inputs are not permitted; allowed keys here: "
         r"max_keypoints"),
        ({"localization": {"coarse": {"pose": "pooled", "rerank": False,
                                      "clustering": {"method": "none"}}}},
         r"first_global_descriptor: its pose stands where candidates agree, and "
         r"localization\.coarse\.pose: pooled makes no candidate poses"),
    ],
)
def test_bad_values_name_the_file_and_key(tmp_path, change, expected):
    path = write(tmp_path / "bad.yaml", {"extends": str(DEFAULT_RECIPE), **change})
    with pytest.raises(RecipeError, match=expected) as error:
        load_recipe(path)
    assert str(path) in str(error.value)


def test_missing_required_component(tmp_path):
    path = write(tmp_path / "bare.yaml", {"name": "bare"})
    with pytest.raises(RecipeError, match="local_feature: required key is missing"):
        load_recipe(path)


def test_extends_cycle_is_reported(tmp_path):
    write(tmp_path / "a.yaml", {"extends": "b.yaml"})
    write(tmp_path / "b.yaml", {"extends": "a.yaml"})
    with pytest.raises(RecipeError, match="cycle"):
        load_recipe(tmp_path / "a.yaml")


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(RecipeError, match="does not exist"):
        load_recipe(tmp_path / "nope.yaml")
    (tmp_path / "broken.yaml").write_text("name: [unclosed\n")
    with pytest.raises(RecipeError, match="not valid YAML"):
        load_recipe(tmp_path / "broken.yaml")


def test_snapshot_records_plugin_versions():
    snapshot = recipe_snapshot(load_recipe(DEFAULT_RECIPE))
    assert snapshot["versions"]["local_feature"]["package"] == "rlocs"
    assert "rlocs" in snapshot["versions"]
    assert snapshot["local_feature"]["params"]["root_sift"] is True


def test_a_snapshot_loads_again_as_the_same_recipe(tmp_path):
    """A map's rlocs/recipe.yaml (with its `versions:` record) is a recipe to localize with."""
    snapshot = recipe_snapshot(load_recipe(DEFAULT_RECIPE, ["localization.retrieval_top_k=4"]))
    path = tmp_path / "recipe.yaml"
    path.write_text(snapshot_to_yaml(snapshot))
    assert recipe_snapshot(load_recipe(path)) == snapshot


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("localization.retrieval_top_k=0",
         r"^--set localization.retrieval_top_k=0: localization\.retrieval_top_k: Input should be "
         r"greater than 0"),
        ("local_feature.params.max_keypoints=-5",
         r"^--set local_feature.params.max_keypoints=-5: local_feature\.params: max_keypoints: "),
        ("matcher.plugin=nope", r"^--set matcher.plugin=nope: matcher\.plugin: unknown matcher"),
        ("localization={retrieval_top_k: x}", r"^--set localization=\{retrieval_top_k: x\}: "),
        ("name=[unclosed", r"^--set 'name=\[unclosed': the value is not valid YAML"),
    ],
)
def test_errors_of_a_set_value_name_the_override_not_the_file(override, expected):
    with pytest.raises(RecipeError, match=expected) as error:
        load_recipe(DEFAULT_RECIPE, [override])
    assert str(DEFAULT_RECIPE) not in str(error.value)


def test_the_file_is_blamed_for_its_own_keys_beside_an_override(tmp_path):
    path = write(tmp_path / "bad.yaml", {"extends": str(DEFAULT_RECIPE),
                                        "localization": {"retrieval_top_k": 0}})
    with pytest.raises(RecipeError, match=rf"^{path}: localization\.retrieval_top_k"):
        load_recipe(path, ["localization.min_inliers=20"])


def test_set_can_fill_an_optional_stage_left_null():
    recipe = load_recipe(DEFAULT_RECIPE, ["segmenter=null", "segmenter.plugin=label_images",
                                          "segmenter.params.roots=[labels]"])
    assert recipe.segmenter.plugin == "label_images"
