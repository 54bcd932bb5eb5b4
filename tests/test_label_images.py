"""The label_images segmenter, on Cityscapes' files and on the synthetic street's, and the
semantic votes of a map built with it."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from rlocs_core.errors import InputError, PluginError
from rlocs_core.io.images import read_image
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import load_map
from rlocs_core.point_attributes import SEMANTIC_LABEL, SEMANTIC_VOTE_SHARE
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.segmentation.labels import sample_labels
from rlocs_core.testing import check_segmenter
from rlocs_plugins.label_images import placeholder_values
from tests.conftest import DEFAULT_RECIPE, SHARED

CITYSCAPES = SHARED / "datasets" / "cityscapes_sample"
CITYSCAPES_IMAGE = "frankfurt_000000_000294_leftImg8bit.png"
CITYSCAPES_PATTERN = "{dir}{city_stem}_gtFine_labelTrainIds.png"


def label_images(**params):
    return default_registry().create("segmenter", "label_images", params)


def write_labels(path: Path, labels: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), labels)
    return path


def test_cityscapes_labels_are_the_train_id_file():
    if not (CITYSCAPES / CITYSCAPES_IMAGE).is_file():
        pytest.skip(f"{CITYSCAPES} is absent: the Cityscapes sample comes with ../shared")
    plugin = label_images(roots=[str(CITYSCAPES)], pattern=CITYSCAPES_PATTERN)
    image = read_image(CITYSCAPES / CITYSCAPES_IMAGE)
    labels = check_segmenter(plugin, image, name=CITYSCAPES_IMAGE)
    truth = cv2.imread(str(CITYSCAPES / "frankfurt_000000_000294_gtFine_labelTrainIds.png"),
                       cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(labels, truth)


def test_placeholders_cover_cityscapes_folders_and_plain_names():
    assert placeholder_values("frankfurt/frankfurt_000000_000294_leftImg8bit.png") == {
        "name": "frankfurt/frankfurt_000000_000294_leftImg8bit.png",
        "dir": "frankfurt/",
        "stem": "frankfurt_000000_000294_leftImg8bit",
        "city_stem": "frankfurt_000000_000294",
    }
    assert placeholder_values("map_0003.png") == {
        "name": "map_0003.png", "dir": "", "stem": "map_0003", "city_stem": "map_0003"}


def test_roots_are_searched_in_order_with_the_name_folder(tmp_path):
    labels = np.arange(12, dtype=np.uint8).reshape(3, 4)
    write_labels(tmp_path / "b" / "aachen" / "x_gtFine_labelTrainIds.png", labels)
    write_labels(tmp_path / "c" / "aachen" / "x_gtFine_labelTrainIds.png", labels + 1)
    plugin = label_images(roots=[str(tmp_path / r) for r in "abc"], pattern=CITYSCAPES_PATTERN)
    image = np.zeros((3, 4, 3), np.uint8)
    result = check_segmenter(plugin, image, name="aachen/x_leftImg8bit.png")
    np.testing.assert_array_equal(result, labels)
    assert result.dtype == np.int32


def test_a_missing_file_names_the_image_the_roots_and_the_pattern(tmp_path):
    plugin = label_images(roots=[str(tmp_path / "a"), str(tmp_path / "b")])
    with pytest.raises(InputError) as error:
        plugin.segment_named("sub/map_0001.png", np.zeros((3, 4, 3), np.uint8))
    message = str(error.value)
    for part in ("sub/map_0001.png", str(tmp_path / "a"), str(tmp_path / "b"),
                 "{stem}.labels.png", "map_0001.labels.png"):
        assert part in message


def test_a_label_file_of_another_size_is_an_error_naming_both_sizes(tmp_path):
    path = write_labels(tmp_path / "map_0001.labels.png", np.zeros((3, 4), np.uint8))
    plugin = label_images(roots=[str(tmp_path)])
    with pytest.raises(InputError) as error:
        plugin.segment_named("map_0001.png", np.zeros((6, 8, 3), np.uint8))
    assert str(path) in str(error.value)
    assert "4x3" in str(error.value) and "8x6" in str(error.value)


def test_a_colour_label_file_is_refused(tmp_path):
    write_labels(tmp_path / "map_0001.labels.png", np.zeros((3, 4, 3), np.uint8))
    with pytest.raises(InputError, match="one channel"):
        label_images(roots=[str(tmp_path)]).segment_named("map_0001.png",
                                                          np.zeros((3, 4, 3), np.uint8))


def test_pixels_alone_cannot_be_labelled(tmp_path):
    with pytest.raises(InputError, match="segment_named"):
        label_images(roots=[str(tmp_path)]).segment(np.zeros((3, 4, 3), np.uint8))


def test_bad_params_are_refused():
    with pytest.raises(PluginError, match="roots"):
        label_images()
    with pytest.raises(PluginError, match="city_stem"):
        label_images(roots=["."], pattern="{town}.png")


def test_synthetic_labels_pass_the_segmenter_contract(small_scene):
    plugin = label_images(roots=[str(small_scene / "annotations" / "mapping")])
    image = read_image(small_scene / "mapping" / "sensors" / "records_data" / "map_0000.png")
    check_segmenter(plugin, image, name="map_0000.png")


@pytest.fixture(scope="module")
def semantic_map(small_scene, tmp_path_factory) -> Path:
    """``small_scene``'s map built by the default recipe plus the label_images segmenter."""
    root = tmp_path_factory.mktemp("semantic")
    recipe_path = root / "semantic.yaml"
    roots = [str(small_scene / "annotations" / "mapping")]
    recipe_path.write_text(
        f"extends: {DEFAULT_RECIPE}\nname: default-labels\n"
        f"segmenter: {{plugin: label_images, params: {{roots: {roots}}}}}\n"
    )
    out = root / "map"
    build_map(load_recipe(recipe_path), small_scene / "mapping", out, None, show_progress=False)
    return out


def test_a_map_with_a_segmenter_records_it(semantic_map):
    scene_map = load_map(semantic_map)
    assert scene_map.has_semantics
    assert scene_map.manifest.segmenter.plugin == "label_images"
    assert scene_map.point_attributes[SEMANTIC_LABEL].shape == scene_map.points3d.shape[:1]


def test_point_labels_agree_with_the_rendered_labels(semantic_map, small_scene):
    # Independent of the keypoints: the rendered label where each point projects.
    scene_map = load_map(semantic_map)
    votes = [[] for _ in scene_map.points3d]
    for image in scene_map.images:
        stem = Path(image.name).stem
        rendered = cv2.imread(str(small_scene / "annotations" / "mapping" / f"{stem}.labels.png"),
                              cv2.IMREAD_UNCHANGED)
        ids = scene_map.point_ids[image.name]
        seen = np.flatnonzero(ids >= 0)
        pixels = image.camera.project(image.cam_from_world.transform(scene_map.points3d[ids[seen]]))
        for point, label in zip(ids[seen], sample_labels(rendered, pixels), strict=True):
            votes[point].append(label)
    truth = np.array([np.bincount(v).argmax() for v in votes])
    labels = scene_map.point_attributes[SEMANTIC_LABEL]
    share = scene_map.point_attributes[SEMANTIC_VOTE_SHARE]
    assert np.mean(labels == truth) > 0.9
    assert np.median(share) == 1.0 and np.mean(share == 1.0) > 0.8


def test_an_image_without_a_label_file_is_labelled_by_the_fallback(tmp_path):
    weights = SHARED / "weights" / "espnetv2"
    if not weights.is_dir():
        pytest.skip(f"{weights} is absent: the pretrained weights come with ../shared")
    fallback = {"plugin": "espnetv2", "params": {"weights": str(weights), "max_size": 256}}
    labels = np.full((48, 64), 7, np.uint8)
    write_labels(tmp_path / "labelled.labels.png", labels)
    plugin = label_images(roots=[str(tmp_path)], fallback=fallback)
    image = np.random.default_rng(0).integers(0, 256, (48, 64, 3), np.uint8)
    np.testing.assert_array_equal(plugin.segment_named("labelled.png", image), labels)
    predicted = plugin.segment_named("unlabelled.png", image)
    espnet = default_registry().create("segmenter", "espnetv2", fallback["params"])
    np.testing.assert_array_equal(predicted, espnet.segment(image))
    # Without a fallback the same image is the error that says how to get one.
    with pytest.raises(InputError, match=r"no label file for image unlabelled\.png.*fallback"):
        label_images(roots=[str(tmp_path)]).segment_named("unlabelled.png", image)


def test_a_fallback_is_validated_with_the_recipe_not_when_first_used(tmp_path):
    with pytest.raises(PluginError, match=r"fallback.*unknown segmenter plugin 'espnet'"):
        label_images(roots=[str(tmp_path)], fallback={"plugin": "espnet"})
    with pytest.raises(PluginError, match="cannot be label_images"):
        label_images(roots=[str(tmp_path)], fallback={"plugin": "label_images"})
    with pytest.raises(PluginError, match=r"fallback.*espnetv2.*scale"):
        label_images(roots=[str(tmp_path)], fallback={"plugin": "espnetv2",
                                                      "params": {"scale": 3.0}})
