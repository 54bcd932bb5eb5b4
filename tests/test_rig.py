"""Rig frames (docs/rigs.md): a rig's cameras at one timestamp are localized jointly by the
generalized absolute pose, each camera's pose its place in the rig composed with the rig's; a
camera that finds no pose alone gets the rig's, marked so."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from rlocs_core.geometry import Pose, position_error, rotation_error_deg
from rlocs_core.io.sessions import read_rigs, read_session, read_trajectories
from rlocs_core.localization.rig import FROM_RIG, JOINT, TRACKED, rig_frames
from rlocs_core.localization.session import QUERY_RECORDS, localize_session
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.synthetic.walk import RIG_CAMERA

from .conftest import DEFAULT_RECIPE


def errors(out, walk):
    truth = read_trajectories(walk / "ground_truth" / "walk_rig" / "trajectories.txt",
                              walk / "walk_rig" / "sensors" / "rigs.txt")
    session = read_session(walk / "walk_rig", require_poses=False)
    keys = {image.name: image.key for image in session.images}
    records = json.loads((out / QUERY_RECORDS).read_text())
    found = {}
    for record in records:
        if record["localized"]:
            pose = Pose.from_quaternion(np.array(record["qvec_wxyz"]), np.array(record["tvec"]))
            truth_pose = truth[keys[record["name"]]]
            found[record["name"]] = (position_error(pose, truth_pose),
                                     rotation_error_deg(pose, truth_pose))
    return records, found


BLIND = "right_0003.png"  # one camera of one frame sees nothing (a covered lens)


@pytest.fixture(scope="module")
def joint_and_alone(small_map, small_walk, tmp_path_factory):
    """The walk's rig session, one image blanked, localized jointly and each image alone."""
    out = tmp_path_factory.mktemp("rig")
    session = out / "walk_rig"
    shutil.copytree(small_walk / "walk_rig", session)
    blind = next((session / "sensors" / "records_data").rglob(BLIND))
    cv2.imwrite(str(blind), np.zeros_like(cv2.imread(str(blind))))
    for name, overrides in (("joint", []), ("alone", ["localization.rig.enabled=false"])):
        localize_session(load_recipe(DEFAULT_RECIPE, overrides), small_map, session,
                         out / name, show_progress=False)
    return out


def test_a_rig_frame_is_localized_jointly(joint_and_alone, small_walk):
    records, found = errors(joint_and_alone / "joint", small_walk)
    _, alone = errors(joint_and_alone / "alone", small_walk)
    assert all(record["rig"]["rig"] == "rig" and record["rig"]["cameras"] == 2
               for record in records)
    assert {record["rig"]["path"] for record in records} <= {JOINT, TRACKED, FROM_RIG}
    # Every image gets a pose, the blind one too; alone, the blind one gets none.
    assert len(found) == len(records) > len(alone)
    assert not any(name.endswith(BLIND) for name in alone)
    assert all(metres < 0.25 and degrees < 2.0 for metres, degrees in found.values()), found
    # One rig pose per frame: both cameras' records carry the same one.
    by_rig_pose = {}
    for record in records:
        by_rig_pose.setdefault(json.dumps(record["rig"]["rig_from_world"]), []).append(record)
    assert all(len(group) == 2 for group in by_rig_pose.values())
    assert np.median([m for m, _ in found.values()]) <= 1.5 * np.median(
        [m for m, _ in alone.values()]) + 0.005


def test_a_camera_that_sees_nothing_gets_the_rig_s_pose_marked(joint_and_alone, small_walk):
    records, found = errors(joint_and_alone / "joint", small_walk)
    record = next(r for r in records if r["name"].endswith(BLIND))
    assert record["localized"] and record["rig"]["path"] == FROM_RIG
    assert record["rig"]["own_inliers"] == 0 and record["num_inliers"] == 0
    metres, degrees = found[record["name"]]
    assert metres < 0.25 and degrees < 2.0


def test_frames_group_a_rig_s_cameras_at_one_timestamp(small_walk):
    session = read_session(small_walk / "walk_rig", require_poses=False)
    rigs = read_rigs(small_walk / "walk_rig")
    assert set(rigs) == {"cam", RIG_CAMERA} and {rig for rig, _ in rigs.values()} == {"rig"}
    frames = rig_frames(session.images, rigs)
    assert len(frames) == len(session.images) // 2
    assert all(len({image.key[0] for image in frame}) == 1 and len(frame) == 2
               for frame in frames)
    alone = rig_frames(session.images, {})
    assert [len(frame) for frame in alone] == [1] * len(session.images)
