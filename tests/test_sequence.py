"""Sequences: a camera's frames localized one at a time, each tracked from the pose its
predecessors predict where that holds, else localized in full; the path each took is
recorded, and a frame is never given a pose it was not verified with."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rlocs_core.config.settings import SequenceSettings
from rlocs_core.geometry import Pose, position_error, rotation_error_deg
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization import Localizer, QueryResult
from rlocs_core.localization.sequence import (
    FULL,
    LOST,
    TRACKED,
    Sequence,
    SequenceLocalizer,
    predict,
)
from rlocs_core.localization.session import localize_session
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import DEFAULT_RECIPE


@pytest.fixture(scope="module")
def localizer(small_map):
    return Localizer(load_map(small_map), load_recipe(DEFAULT_RECIPE))


def frames_of(walk, kind="day"):
    session = read_session(walk / f"walk_{kind}", require_poses=False)
    truth = read_trajectories(walk / "ground_truth" / f"walk_{kind}" / "trajectories.txt")
    return session.images, truth


def test_a_constant_motion_is_carried_on():
    start = Pose(Rotation.from_euler("xyz", [5, -20, 3], degrees=True).as_matrix(),
                 np.array([1.0, -2.0, 4.0]))
    motion = Pose(Rotation.from_euler("y", 4, degrees=True).as_matrix(), np.array([0.1, 0, 0.3]))
    second = motion.compose(start)
    third = motion.compose(second)
    found = predict((10, start), (12, second), 14)
    assert position_error(found, third) < 1e-9 and rotation_error_deg(found, third) < 1e-4
    halfway = predict((10, start), (12, second), 13)
    assert 0.0 < position_error(halfway, second) < position_error(third, second)


def test_frames_are_tracked_between_full_localizations(small_walk, localizer):
    images, truth = frames_of(small_walk)
    sequence = SequenceLocalizer(localizer, SequenceSettings(enabled=True, full_every=4))
    results = [sequence.localize_file(image) for image in images]
    # The second frame has no motion to go on: one pose alone predicts nothing.
    assert [r.sequence for r in results] == [FULL, FULL, TRACKED, TRACKED, TRACKED, FULL,
                                             TRACKED, TRACKED]
    for image, result in zip(images, results, strict=True):
        assert result.localized and result.confidence is not None
        assert position_error(result.cam_from_world, truth[image.key]) < 0.05
        assert rotation_error_deg(result.cam_from_world, truth[image.key]) < 0.5
    tracked = [r for r in results if r.sequence == TRACKED]
    assert all("retrieval" not in r.seconds and r.candidates == [] for r in tracked)
    # trusted without Module IV's Monte-Carlo spread, by the model fitted without it
    assert all(r.uncertainty is None and r.refinement == [] for r in tracked)


def test_a_tracked_frame_refined_as_any_query_has_its_spread(small_walk, localizer):
    images, truth = frames_of(small_walk)
    sequence = SequenceLocalizer(localizer, SequenceSettings(enabled=True,
                                                             refine_tracked=True))
    results = [sequence.localize_file(image) for image in images[:3]]
    assert [r.sequence for r in results] == [FULL, FULL, TRACKED]
    assert results[2].uncertainty is not None and results[2].refinement
    assert position_error(results[2].cam_from_world, truth[images[2].key]) < 0.05


def test_a_lost_frame_is_localized_in_full_and_tracking_resumes(small_walk, localizer):
    images, truth = frames_of(small_walk)
    sequence = SequenceLocalizer(localizer, SequenceSettings(enabled=True))
    for image in images[:3]:
        sequence.localize_file(image)
    blank = np.full((240, 320, 3), 127, np.uint8)  # the camera covered: nothing to track
    camera = images[3].camera
    lost = sequence.localize(images[3].name, blank, camera, images[3].key[0])
    assert lost.sequence == LOST and not lost.localized
    # One localized frame within max_gap: no motion to predict from, so the next two frames
    # are localized in full, and tracking resumes on the third.
    after = [sequence.localize_file(image) for image in images[4:7]]
    assert [r.sequence for r in after] == [FULL, FULL, TRACKED]
    for image, result in zip(images[4:7], after, strict=True):
        assert position_error(result.cam_from_world, truth[image.key]) < 0.05
    with pytest.raises(ValueError, match="is not after the previous frame's"):
        sequence.localize_file(images[0])


def test_a_session_as_a_sequence_records_each_frame_s_path(small_walk, small_map, tmp_path):
    recipe = load_recipe(DEFAULT_RECIPE, ["localization.sequence.enabled=true"])
    run = localize_session(recipe, small_map, small_walk / "walk_rig", tmp_path / "out",
                           show_progress=False)
    records = json.loads((tmp_path / "out" / "queries.json").read_text())
    paths = {record["name"]: record["sequence"] for record in records}
    # Each camera of the rig is its own sequence, each starting in full.
    assert paths["walk_0000.png"] == paths["right_0000.png"] == FULL
    assert sum(path == TRACKED for path in paths.values()) >= 10
    truth = read_trajectories(small_walk / "ground_truth" / "walk_rig" / "trajectories.txt")
    for key, pose in run.estimates.items():
        assert position_error(pose, truth[key]) < 0.25


class ScriptedLocalizer:
    """Stands in for the map's localizer to test the sequence's gates alone: full
    localization finds ``full_inliers`` at the identity pose, tracking ``tracked_inliers``
    at the prediction, both with confidence 0.99."""

    def __init__(self, full_inliers: int, tracked_inliers: int) -> None:
        self.full_inliers, self.tracked_inliers = full_inliers, tracked_inliers

    def _result(self, name: str, pose: Pose, inliers: int) -> QueryResult:
        return QueryResult(name, pose, num_inliers=inliers, confidence=0.99)

    def localize(self, name, pixels, camera, image_path=None, prior=None) -> QueryResult:
        return self._result(name, Pose(np.eye(3), np.zeros(3)), self.full_inliers)

    def track(self, name, pixels, camera, prediction, image_path=None, radius_px=None,
              refine=False):
        return self._result(name, prediction, self.tracked_inliers)


@pytest.mark.parametrize(("tracked_inliers", "expected"), [(400, TRACKED), (150, LOST)])
def test_tracking_that_keeps_few_of_the_last_frame_s_inliers_is_lost(tracked_inliers,
                                                                      expected):
    sequence = Sequence(SequenceSettings(enabled=True, min_inlier_share=0.5))
    localizer = ScriptedLocalizer(full_inliers=500, tracked_inliers=tracked_inliers)
    pixels = np.zeros((8, 8, 3), np.uint8)
    assert [sequence.localize(localizer, name, pixels, None, timestamp).sequence
            for timestamp, name in enumerate("abc")] == [FULL, FULL, expected]
