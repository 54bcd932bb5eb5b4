"""Recipes and maps that cannot work together are refused up front, with messages that
name the key or attribute at fault and the fix."""

import numpy as np
import pytest

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError
from rlocs_core.localization import Localizer
from rlocs_core.maps.storage import load_map
from rlocs_core.point_attributes import IGNORE_LABEL, SEMANTIC_LABEL, SEMANTIC_VOTE_SHARE
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import DEFAULT_RECIPE, REPO

OC_GEOMETRIC = REPO / "recipes" / "oc-geometric.yaml"
OC_SEMANTIC = REPO / "recipes" / "oc-semantic.yaml"


def label_roots(small_scene) -> str:
    roots = [str(small_scene / "annotations" / s) for s in ("mapping", "query_night")]
    return f"segmenter.params.roots=[{', '.join(roots)}]"


def test_semantic_filter_on_a_map_without_labels_names_the_attribute(small_scene, small_map):
    scene_map = load_map(small_map)
    assert not scene_map.has_semantics and SEMANTIC_LABEL not in scene_map.point_attributes
    recipe = load_recipe(OC_SEMANTIC, [label_roots(small_scene)])
    assert recipe.segmenter is not None
    with pytest.raises(InputError) as error:
        Localizer(scene_map, recipe)
    message = str(error.value)
    assert "'semantic_label'" in message
    assert "observation_filters[1] (semantic_consistency)" in message
    assert "without a segmenter" in message and "segmenter:" in message


def test_the_same_map_localizes_with_the_geometric_filters(small_map):
    localizer = Localizer(load_map(small_map), load_recipe(OC_GEOMETRIC))
    assert [f.name for f in localizer.components.observation_filters] == \
        ["visibility_cone", "reprojection"]
    assert localizer.refiner is not None


def test_semantic_filter_without_a_segmenter_says_the_recipe_has_none(small_map):
    scene_map = load_map(small_map)
    count = len(scene_map.points3d)
    scene_map.point_attributes[SEMANTIC_LABEL] = np.full(count, IGNORE_LABEL, np.int64)
    scene_map.point_attributes[SEMANTIC_VOTE_SHARE] = np.ones(count)
    recipe = load_recipe(OC_SEMANTIC, ["segmenter=null"])
    assert recipe.segmenter is None
    with pytest.raises(InputError) as error:
        Localizer(scene_map, recipe)
    message = str(error.value)
    assert "observation_filters[1] (semantic_consistency)" in message
    assert "the recipe has no `segmenter:`" in message


def test_rlocs_localize_reports_the_missing_attribute(small_scene, small_map, tmp_path,
                                                      capsys):
    out = tmp_path / "out"
    code = main(["--quiet", "localize", str(OC_SEMANTIC), "--set", label_roots(small_scene),
                 "--map", str(small_map), "--query", str(small_scene / "query_night"),
                 "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.startswith("rlocs: error: ") and "'semantic_label'" in captured.err
    assert not out.exists()  # nothing half-written


def recipe_check(capsys, *overrides: str) -> tuple[int, str]:
    argv = ["recipe", "check", str(DEFAULT_RECIPE)]
    for override in overrides:
        argv += ["--set", override]
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.err


def test_recipe_check_accepts_the_shipped_oc_recipes(capsys):
    for recipe in (OC_GEOMETRIC, OC_SEMANTIC):
        assert main(["recipe", "check", str(recipe)]) == 0
        captured = capsys.readouterr()
        assert "observation_filters" in captured.out and captured.err == ""


@pytest.mark.parametrize(("override", "key"), [
    ("localization.coarse.clustering.eps=-1", "localization.coarse.clustering.eps"),
    ("localization.coarse.clustering.min_samples=0",
     "localization.coarse.clustering.min_samples"),
    ("localization.coarse.clustering.method=kmeans", "localization.coarse.clustering.method"),
    ("localization.coarse.min_candidate_inliers=0", "localization.coarse.min_candidate_inliers"),
    ("localization.refinement.max_iterations=0", "localization.refinement.max_iterations"),
    ("localization.refinement.ratio_threshold=1.5", "localization.refinement.ratio_threshold"),
    ("localization.refinement.search_radius_px=-3", "localization.refinement.search_radius_px"),
    ("localization.refinement.subset_fractions=[0.5, 1.2]",
     "localization.refinement.subset_fractions"),
    ("localization.refinement.point_descriptors=mean",
     "localization.refinement.point_descriptors"),
])
def test_recipe_check_rejects_bad_localization_settings_naming_the_key(capsys, override, key):
    code, err = recipe_check(capsys, override)
    assert code != 0
    assert key in err, err
    assert f"--set {override}" in err, "the error names the override that caused it"


def test_pooled_pose_with_dbscan_is_rejected_with_the_fix(capsys):
    code, err = recipe_check(capsys, "localization.coarse.pose=pooled")
    assert code != 0
    assert "localization.coarse" in err
    assert "clustering.method: none" in err and "rerank: false" in err
    assert "pose: per_candidate" in err
    # the fix it names is taken, and then the default's first tier, which needs candidate
    # poses, is named with its own fix
    pooled = ["localization.coarse.pose=pooled", "localization.coarse.clustering.method=none",
              "localization.coarse.rerank=false"]
    code, err = recipe_check(capsys, *pooled)
    assert code != 0 and "set first_global_descriptor: null" in err
    code, err = recipe_check(capsys, *pooled, "first_global_descriptor=null")
    assert code == 0 and err == ""


def test_an_unknown_observation_filter_is_rejected_naming_its_position(capsys):
    code, err = recipe_check(capsys, "observation_filters=[{plugin: no_such_filter}]")
    assert code != 0
    assert "observation_filters[0].plugin" in err and "no_such_filter" in err
    assert "visibility_cone" in err  # the installed ones are listed
    code, err = recipe_check(
        capsys, "observation_filters=[{plugin: reprojection}, {plugin: cone}]")
    assert code != 0 and "observation_filters[1].plugin" in err


def test_bad_observation_filter_params_name_the_filter_and_key(capsys):
    code, err = recipe_check(
        capsys, "observation_filters=[{plugin: visibility_cone, params: {angle_slack: 0.5}}]")
    assert code != 0
    assert "observation_filters[0].params" in err and "angle_slack" in err


def test_the_python_api_rejects_an_image_of_another_size_than_its_camera(small_scene,
                                                                         small_map):
    from rlocs_core.io.images import read_image
    from rlocs_core.io.sessions import read_session

    localizer = Localizer(load_map(small_map), load_recipe(DEFAULT_RECIPE))
    image = read_session(small_scene / "query_day", require_poses=False).images[0]
    pixels = read_image(image.path)
    assert localizer.localize(image.name, pixels, image.camera).localized
    with pytest.raises(InputError, match=rf"{image.name} is 160x120 pixels.*320x240"):
        localizer.localize(image.name, pixels[::2, ::2], image.camera)


def test_localizers_of_one_map_share_one_retrieval_index_only_for_it(small_map):
    """The service's workers do, so that the map's descriptors are indexed once."""
    scene_map, recipe = load_map(small_map), load_recipe(DEFAULT_RECIPE)
    first = Localizer(scene_map, recipe)
    second = Localizer(scene_map, recipe, retriever=first.retriever)
    assert second.retriever.index is first.retriever.index
    with pytest.raises(ValueError, match="another map or with other settings"):
        Localizer(load_map(small_map), recipe, retriever=first.retriever)
    with pytest.raises(ValueError, match="another map or with other settings"):
        Localizer(scene_map, load_recipe(DEFAULT_RECIPE, ["retrieval.index=ivf"]),
                  retriever=first.retriever)
