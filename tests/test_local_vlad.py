"""Retrieval from the query's own local features (``global_descriptor: vlad``): the map's
descriptors come from its features, the query is described without a second pass over
its pixels, and the whole pipeline localizes as with DenseVLAD."""

import numpy as np
import pytest

from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.geometry import position_error
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization import Localizer
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_plugins.local_vlad import LocalFeatureVLAD, LocalVladParams
from tests.conftest import DEFAULT_RECIPE

VLAD = ["global_descriptor.plugin=vlad", "global_descriptor.params={clusters: 16}"]


@pytest.fixture(scope="module")
def vlad_map(small_scene, tmp_path_factory):
    recipe = load_recipe(DEFAULT_RECIPE, VLAD)
    out = tmp_path_factory.mktemp("vlad-map") / "map"
    build_map(recipe, small_scene / "mapping", out, None, show_progress=False)
    return recipe, load_map(out)


def test_the_map_is_described_from_its_own_features(vlad_map):
    _, scene_map = vlad_map
    descriptor = LocalFeatureVLAD(LocalVladParams(clusters=16))
    descriptor.load_state(scene_map.global_state)
    first = scene_map.images[0].name
    np.testing.assert_allclose(descriptor.describe_features(scene_map.features[first]),
                               scene_map.global_descriptors[0], atol=1e-6)


def test_day_queries_are_localized_and_retrieval_reads_no_pixels(vlad_map, small_scene,
                                                                 monkeypatch):
    recipe, scene_map = vlad_map
    localizer = Localizer(scene_map, recipe)
    monkeypatch.setattr(LocalFeatureVLAD, "describe", None)  # would fail if the core called it
    truth = read_trajectories(small_scene / "ground_truth" / "query_day" / "trajectories.txt")
    for image in read_session(small_scene / "query_day", require_poses=False).images:
        result = localizer.localize_file(image)
        assert position_error(result.cam_from_world, truth[image.key]) < 0.05, image.name


def test_features_of_another_dimension_are_refused(vlad_map):
    _, scene_map = vlad_map
    descriptor = LocalFeatureVLAD(LocalVladParams(clusters=16))
    descriptor.load_state(scene_map.global_state)
    other = Features(np.zeros((5, 2), np.float32), np.ones(5, np.float32),
                     np.ones((5, 64), np.float32) / 8.0)
    with pytest.raises(InputError, match="rebuild the map"):
        descriptor.describe_features(other)
