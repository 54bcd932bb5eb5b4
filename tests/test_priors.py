"""Position priors (docs/priors.md): a prior narrows retrieval to the map images near it,
never gives a pose of its own, is not used where no map image is near it; GNSS records and a
service upload's fields are placed in a georeferenced map's frame."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pymap3d
import pytest

from rlocs_core.config.settings import SearchSettings
from rlocs_core.errors import InputError
from rlocs_core.geometry import position_error
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization import Localizer
from rlocs_core.localization.candidates import Retriever
from rlocs_core.localization.prior import GNSS, PositionPrior, session_priors
from rlocs_core.maps.manifest import SfmRecord
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.service.errors import RequestError
from rlocs_core.service.prior_fields import PriorFields
from rlocs_core.testing.sfm_sessions import with_gnss

from .conftest import DEFAULT_RECIPE

# A radius of 3 sigma with no floor, so that the small street's 8 images are split.
TIGHT = ["localization.prior.min_radius_m=0"]
ORIGIN = (48.8566, 2.3522, 35.0)


@pytest.fixture(scope="module")
def scene_map(small_map):
    return load_map(small_map)


@pytest.fixture(scope="module")
def localizer(scene_map):
    return Localizer(scene_map, load_recipe(DEFAULT_RECIPE, TIGHT))


@pytest.fixture(scope="module")
def query(small_scene):
    session = read_session(small_scene / "query_day", require_poses=False)
    truth = read_trajectories(small_scene / "ground_truth" / "query_day" / "trajectories.txt")
    image = session.images[0]
    return image, truth[image.key]


def centres(scene_map):
    return {image.name: image.cam_from_world.center for image in scene_map.images}


def test_a_prior_narrows_retrieval_to_the_images_near_it(localizer, scene_map, query):
    image, truth = query
    prior = PositionPrior(truth.center, 2.0)
    result = localizer.localize_file(image, prior)
    record = result.to_json()["prior"]
    near = {name for name, c in centres(scene_map).items()
            if np.linalg.norm(c - truth.center) <= 6.0}
    assert record["used"] and record["radius_m"] == 6.0
    assert 0 < record["images_within"] == len(near) < len(scene_map.images)
    assert result.retrieved and set(result.retrieved) <= near
    assert result.localized and position_error(result.cam_from_world, truth) < 0.25


def test_a_prior_elsewhere_leaves_only_its_images_and_gives_no_pose_of_its_own(
        localizer, scene_map, query):
    image, truth = query
    far = max(scene_map.images, key=lambda i: np.linalg.norm(i.cam_from_world.center
                                                              - truth.center))
    prior = PositionPrior(far.cam_from_world.center, 0.5)
    result = localizer.localize_file(image, prior)
    assert set(result.retrieved) <= {name for name, c in centres(scene_map).items()
                                     if np.linalg.norm(c - prior.position) <= 1.5}
    # Whatever the candidates, a returned pose is verified, so it is the query's, not the
    # prior's.
    if result.localized:
        assert position_error(result.cam_from_world, truth) < 0.25


def test_a_prior_with_no_map_image_near_it_is_not_used(localizer, query):
    image, truth = query
    away = localizer.localize_file(image, PositionPrior(truth.center + np.array([1e3, 0, 0]),
                                                        1.0))
    plain = localizer.localize_file(image)
    assert away.to_json()["prior"] == {**away.to_json()["prior"], "used": False,
                                       "images_within": 0}
    assert plain.prior is None and plain.to_json()["prior"] is None
    assert away.retrieved == plain.retrieved
    np.testing.assert_array_equal(away.cam_from_world.rotation, plain.cam_from_world.rotation)
    np.testing.assert_array_equal(away.cam_from_world.translation,
                                  plain.cam_from_world.translation)


def test_retrieval_among_images_is_the_best_of_them_ties_by_index(scene_map):
    retriever = Retriever(scene_map, SearchSettings())
    descriptor = scene_map.global_descriptors[3]
    among = np.array([6, 1, 3, 5])
    found = retriever.retrieve(descriptor, 3, among)
    scores = scene_map.global_descriptors[among] @ descriptor
    order = among[np.lexsort((among, -scores))][:3]
    assert [c.name for c in found] == [scene_map.images[i].name for i in order]
    assert found[0].name == scene_map.images[3].name
    tied = Retriever(scene_map, SearchSettings(), np.ones_like(scene_map.global_descriptors))
    assert [c.name for c in tied.retrieve(descriptor, 2, among)] == [
        scene_map.images[1].name, scene_map.images[3].name]


def test_a_prior_is_three_finite_coordinates_and_a_positive_sigma():
    with pytest.raises(InputError, match="3 finite coordinates"):
        PositionPrior([1.0, np.nan, 0.0], 1.0)
    with pytest.raises(InputError, match="standard deviation"):
        PositionPrior([1.0, 2.0, 0.0], 0.0)


def georeferenced(scene_map):
    """``scene_map`` as if structure from motion had aligned it to GNSS around ORIGIN."""
    record = SfmRecord(mapper="incremental", num_images=8, num_registered=8, num_models=1,
                       scale_source="gnss", geographic_origin=ORIGIN)
    return dataclasses.replace(scene_map, manifest=scene_map.manifest.model_copy(
        update={"sfm": record}))


def test_gnss_records_of_a_query_session_become_priors_in_a_georeferenced_map(
        scene_map, small_scene, tmp_path):
    session_dir = tmp_path / "query_day"
    shutil.copytree(small_scene / "query_day", session_dir)
    truth = tmp_path / "truth"
    shutil.copytree(small_scene / "query_day", truth)
    shutil.copy(small_scene / "ground_truth" / "query_day" / "trajectories.txt",
                truth / "sensors" / "trajectories.txt")
    noisy = with_gnss(session_dir, truth, ORIGIN, noise_m=0.0)
    session = read_session(session_dir, require_poses=False)
    settings = load_recipe(DEFAULT_RECIPE).localization.prior
    assert session_priors(session, scene_map, settings) == {}  # not georeferenced
    priors = session_priors(session, georeferenced(scene_map), settings)
    assert sorted(priors) == sorted(image.name for image in session.images)
    for image, centre in zip(session.images, noisy, strict=True):
        assert priors[image.name].source == GNSS
        assert priors[image.name].sigma_m == settings.gnss_sigma_m
        np.testing.assert_allclose(priors[image.name].position, centre, atol=1e-3)


def test_an_upload_s_prior_fields_are_checked_and_placed(scene_map):
    settings = load_recipe(DEFAULT_RECIPE).localization.prior
    with pytest.raises(RequestError) as missing:
        PriorFields(latitude=48.0).check()
    assert missing.value.field == "longitude"
    with pytest.raises(RequestError) as both:
        PriorFields(position="1, 2, 3", latitude=48.0, longitude=2.0).check()
    assert both.value.field == "prior_position"
    with pytest.raises(RequestError) as flat:
        PriorFields(latitude=48.0, longitude=2.0).prior(scene_map, settings, b"")
    assert flat.value.field == "latitude" and "not georeferenced" in flat.value.message
    with pytest.raises(RequestError) as short:
        PriorFields(position="1, 2").prior(scene_map, settings, b"")
    assert short.value.field == "prior_position"
    caller = PriorFields(position="[1, 2, 3]", sigma_m=0.5).prior(scene_map, settings, b"")
    assert caller.source == "caller" and caller.sigma_m == 0.5
    np.testing.assert_array_equal(caller.position, [1.0, 2.0, 3.0])
    east_north_up = np.array([12.0, -4.0, 1.5])
    fix = pymap3d.enu2geodetic(*east_north_up, *ORIGIN)
    placed = PriorFields(latitude=fix[0], longitude=fix[1], altitude=fix[2]).prior(
        georeferenced(scene_map), settings, b"")
    np.testing.assert_allclose(placed.position, east_north_up, atol=1e-6)
    assert PriorFields().prior(scene_map, settings, b"not an image") is None
