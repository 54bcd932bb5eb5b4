"""Rig frames: the images a camera rig (kapture ``rigs.txt``) took at one timestamp,
localized jointly (``localization.rig``, docs/rigs.md).

Each camera's image is localized alone first (Modules I-IV). Where one or more got a pose,
the most confident gives the rig's pose, and each camera without one is tracked from the
pose the rig puts it at (Module IV's guided matching, as a sequence's frame is). Then the
inliers of every camera with a pose are solved together by pycolmap's generalized absolute
pose (LO-RANSAC and refinement): one rig pose, from which each camera's pose is its place in
the rig composed with it. A camera that found no pose of its own gets the rig's, marked so
(``rig.own_inliers`` 0): the rig was verified by the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pycolmap

from rlocs_core.config.settings import RigSettings
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.sessions import SessionImage
from rlocs_core.localization.localizer import Localizer, from_file
from rlocs_core.localization.prior import PositionPrior
from rlocs_core.localization.records import QueryResult, RigRecord

OWN = "own"  # the camera's own pose was kept: the joint solve did not hold
JOINT = "joint"
TRACKED = "tracked"  # no pose alone; tracked from the rig's, then solved jointly
FROM_RIG = "from_rig"  # no pose alone nor tracked: the rig's pose composed with its place


def rig_frames(images: list[SessionImage], rigs: dict[str, tuple[str, Pose]]
               ) -> list[list[SessionImage]]:
    """The images grouped into frames: a rig's cameras at one timestamp together, every
    other image alone; in the images' order of first appearance."""
    frames: dict[tuple[int, str] | int, list[SessionImage]] = {}
    for position, image in enumerate(images):
        rig = image_rig(image, rigs)
        key = position if rig is None else (image.key[0], rig)
        frames.setdefault(key, []).append(image)
    return list(frames.values())


@dataclass(eq=False)
class RigLocalizer:
    """A localizer's rig frames (``rigs``: ``read_rigs`` of the query session)."""

    localizer: Localizer
    rigs: dict[str, tuple[str, Pose]]
    settings: RigSettings

    def localize_frame(self, images: list[SessionImage],
                       priors: dict[str, PositionPrior] | None = None) -> list[QueryResult]:
        """Each image of one frame localized; a rig's jointly where two or more cameras
        took part and one found a pose."""
        priors = priors or {}
        results = [self.localizer.localize_file(image, priors.get(image.name))
                   for image in images]
        if len(images) < 2 or not self.settings.enabled or image_rig(images[0], self.rigs) is None:
            return results
        localized = [i for i, result in enumerate(results) if result.localized]
        if not localized:
            return results
        anchor = max(localized, key=lambda i: (results[i].confidence or 0.0,
                                               results[i].num_inliers))
        rig_from_world = self._cam_from_rig(images[anchor]).inverse().compose(
            results[anchor].cam_from_world)
        own = [result.num_inliers if result.localized else 0 for result in results]
        for i, result in enumerate(results):
            if not result.localized:
                results[i] = self._tracked(images[i], rig_from_world, result)
        joint = self._joint(images, results)
        self._record(images, results, joint or (rig_from_world, 0), own, joint is not None)
        return results

    def _cam_from_rig(self, image: SessionImage) -> Pose:
        return self.rigs[image.key[1]][1]

    def _tracked(self, image: SessionImage, rig_from_world: Pose,
                 failed: QueryResult) -> QueryResult:
        """``image`` tracked from where the rig puts it; ``failed`` where tracking fails."""
        predicted = self._cam_from_rig(image).compose(rig_from_world)
        tracked = from_file(image, lambda pixels, intrinsics: self.localizer.track(
            image.name, pixels, intrinsics, predicted, image.path))
        return tracked if tracked.localized else failed

    def _joint(self, images: list[SessionImage],
               results: list[QueryResult]) -> tuple[Pose, int] | None:
        """The generalized absolute pose of every camera's inliers: (rig_from_world, its
        inliers), or None where it fails or has under ``min_inliers``."""
        used = [i for i, result in enumerate(results) if result.inliers is not None]
        if not used:
            return None
        points3d = self.localizer.map.points3d
        estimate = pycolmap.estimate_and_refine_generalized_absolute_pose(
            np.vstack([results[i].inliers.pixels for i in used]).astype(np.float64),
            np.vstack([points3d[results[i].inliers.point_ids] for i in used]).astype(np.float64),
            [k for k, i in enumerate(used) for _ in range(len(results[i].inliers.pixels))],
            [self._cam_from_rig(images[i]).to_pycolmap() for i in used],
            [_camera(images[i], results[i]).to_pycolmap() for i in used],
            pycolmap.RANSACOptions(max_error=self.settings.max_error_px))
        if estimate is None:
            return None
        inliers = int(np.count_nonzero(estimate["inlier_mask"]))
        if inliers < self.localizer.settings.min_inliers:
            return None
        return Pose.from_pycolmap(estimate["rig_from_world"]), inliers

    def _record(self, images: list[SessionImage], results: list[QueryResult],
                joint: tuple[Pose, int], own: list[int], solved: bool) -> None:
        """Each camera's pose from the rig's (where solved jointly, or for a camera with no
        pose), and its ``rig`` record."""
        rig_from_world, joint_inliers = joint
        confidence = max((r.confidence or 0.0) for r in results if r.localized)
        for image, result, own_inliers in zip(images, results, own, strict=True):
            if solved or not result.localized:
                path = (JOINT if own_inliers else TRACKED if result.localized else FROM_RIG)
                result.cam_from_world = self._cam_from_rig(image).compose(rig_from_world)
                result.failure, result.confidence = None, result.confidence or confidence
                # a pose this camera held back alone is not the record's pose any more
                result.rejected_pose = None
            else:
                path = OWN
            result.rig = RigRecord(self.rigs[image.key[1]][0], len(images), path,
                                   joint_inliers, own_inliers, rig_from_world)


def image_rig(image: SessionImage, rigs: dict[str, tuple[str, Pose]]) -> str | None:
    """The id of the rig ``image``'s camera belongs to; None for a camera of no rig."""
    rig = rigs.get(image.key[1])
    return None if rig is None else rig[0]


def _camera(image: SessionImage, result: QueryResult) -> Camera:
    """The camera an image's inliers are in: its estimated one, else the one it was
    localized with."""
    if result.estimated_camera is not None:
        return result.estimated_camera
    return result.intrinsics.camera if result.intrinsics is not None else image.camera
