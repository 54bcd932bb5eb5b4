"""Localizing a sequence: frames from one camera, one at a time, in timestamp order.

The poses of the last two localized frames predict the next one (constant velocity). A
frame is first tracked from the prediction (``Localizer.track``: Module IV's guided
matching of the map points in view, no retrieval, no coarse stage, and no Monte-Carlo
spread: its confidence is the tracked model's, fitted without it, unless
``refine_tracked``) and accepted through the same gates as any pose, and only within
``max_prediction_error_*`` of
the prediction, with a confidence of ``min_confidence`` or more and ``min_inlier_share``
of the last localized frame's inliers. Where tracking fails, where there is no prediction
(fewer than two localized frames within ``max_gap``), and every ``full_every`` frames, the
frame is localized in full. No frame gets a pose it was not verified with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rlocs_core.config.settings import SequenceSettings
from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose, position_error, rotation_error_deg
from rlocs_core.io.intrinsics import QueryIntrinsics
from rlocs_core.io.sessions import SessionImage
from rlocs_core.localization.localizer import Localizer, from_file
from rlocs_core.localization.prior import PositionPrior
from rlocs_core.localization.records import QueryResult

TRACKED, FULL, LOST = "tracked", "full", "lost"


class FrameOutOfOrder(InputError, ValueError):
    """A frame whose timestamp is not after the previous frame's of its sequence."""


def predict(earlier: tuple[int, Pose], later: tuple[int, Pose], timestamp: int) -> Pose:
    """The pose at ``timestamp`` if the camera goes on moving as from ``earlier`` to ``later``
    (timestamps with their cam_from_world poses): the relative motion per unit of time,
    rotation and translation alike, carried on."""
    (t0, first), (t1, second) = earlier, later
    step = (timestamp - t1) / (t1 - t0)
    motion = second.compose(first.inverse())  # cam1_from_cam0
    rotation = Rotation.from_matrix(motion.rotation).as_rotvec() * step
    turned = Pose(Rotation.from_rotvec(rotation).as_matrix(), motion.translation * step)
    return turned.compose(second)


@dataclass(frozen=True, eq=False)
class _Localized:
    frame: int  # the frame's place in the sequence
    timestamp: int
    pose: Pose
    inliers: int


@dataclass(eq=False)
class Sequence:
    """What a sequence remembers of its frames: their poses and how they were had. Any
    localizer of the map localizes its next frame (``localize``): the service keeps one per
    device and runs each upload on whichever worker is free."""

    settings: SequenceSettings
    _localized: list[_Localized] = field(default_factory=list)
    _frames: int = 0
    _frames_since_full: int = 0
    _last_timestamp: int | None = None

    def localize(self, localizer: Localizer, name: str, pixels: np.ndarray,
                 camera: Camera | QueryIntrinsics, timestamp: int,
                 image_path: Path | None = None,
                 prior: PositionPrior | None = None) -> QueryResult:
        """The frame at ``timestamp`` (after the frames given before it), tracked where the
        sequence predicts its pose, else localized in full (with ``prior``, where it has
        one); ``sequence`` says which."""
        if self._last_timestamp is not None and timestamp <= self._last_timestamp:
            raise FrameOutOfOrder(f"frame {name}: timestamp {timestamp} is not after the "
                                  f"previous frame's, {self._last_timestamp}")
        prediction = self._prediction(timestamp)
        path = FULL
        if prediction is not None and self._frames_since_full + 1 < self.settings.full_every:
            result = localizer.track(name, pixels, camera, prediction, image_path,
                                     self.settings.search_radius_px,
                                     self.settings.refine_tracked)
            if self._holds(result, prediction):
                return self._answer(result, TRACKED, timestamp)
            path = LOST
        result = localizer.localize(name, pixels, camera, image_path=image_path, prior=prior)
        return self._answer(result, path, timestamp)

    @property
    def next_timestamp(self) -> int:
        """The timestamp of a frame given none: one after the last frame's."""
        return 0 if self._last_timestamp is None else self._last_timestamp + 1
    def _prediction(self, timestamp: int) -> Pose | None:
        """The predicted pose, or None without two localized frames within ``max_gap``: one
        pose alone says nothing of the motion (the pavilion's frame 6, tracked from frame
        2's pose, came out 1.35 m off at confidence 0.93)."""
        recent = [entry for entry in self._localized[-2:]
                  if self._frames - entry.frame <= self.settings.max_gap]
        if len(recent) < 2:
            return None
        first, second = recent
        return predict((first.timestamp, first.pose), (second.timestamp, second.pose),
                       timestamp)

    def _holds(self, result: QueryResult, prediction: Pose) -> bool:
        pose = result.cam_from_world
        before = self._localized[-1].inliers if self._localized else 0
        return (pose is not None and result.confidence is not None
                and result.confidence >= self.settings.min_confidence
                and result.num_inliers >= self.settings.min_inlier_share * before
                and position_error(pose, prediction) <= self.settings.max_prediction_error_m
                and rotation_error_deg(pose, prediction) <= self.settings.max_prediction_error_deg)

    def _answer(self, result: QueryResult, path: str, timestamp: int) -> QueryResult:
        self._frames_since_full = self._frames_since_full + 1 if path == TRACKED else 0
        if result.cam_from_world is not None:
            self._localized.append(_Localized(self._frames, timestamp, result.cam_from_world,
                                              result.num_inliers))
        self._frames += 1
        self._last_timestamp = timestamp
        result.sequence = path
        return result


@dataclass(eq=False)
class SequenceLocalizer:
    """One camera's frames against one localizer, given one at a time (``localize``), each
    answered at once; a live stream and a recorded session go the same way."""

    localizer: Localizer
    settings: SequenceSettings
    sequence: Sequence = field(init=False)

    def __post_init__(self) -> None:
        self.sequence = Sequence(self.settings)

    def localize(self, name: str, pixels: np.ndarray, camera: Camera | QueryIntrinsics,
                 timestamp: int, image_path: Path | None = None,
                 prior: PositionPrior | None = None) -> QueryResult:
        """``Sequence.localize`` with this localizer."""
        return self.sequence.localize(self.localizer, name, pixels, camera, timestamp,
                                      image_path, prior)

    def localize_file(self, image: SessionImage,
                      prior: PositionPrior | None = None) -> QueryResult:
        """``localize`` of a session's image on disk, at its record's timestamp."""
        return from_file(image, lambda pixels, intrinsics: self.localize(
            image.name, pixels, intrinsics, image.key[0], image.path, prior))
