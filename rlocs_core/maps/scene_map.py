"""The map in memory: mapping images with poses, their local features, 3D points and tracks,
and the queries localization makes of them. Its storage on disk is
:mod:`rlocs_core.maps.storage`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from rlocs_core.features import Features
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.sessions import RecordKey
from rlocs_core.maps.manifest import MapManifest
from rlocs_core.maps.map_features import descriptors_at, parts_at
from rlocs_core.point_attributes import DESCRIPTOR_SOURCE


@dataclass(frozen=True, eq=False)
class MapImage:
    """A mapping image: name, record key, intrinsics and known pose."""

    name: str
    key: RecordKey
    camera: Camera
    cam_from_world: Pose


@dataclass(frozen=True, eq=False)
class Tracks:
    """Every track element of a map's points, image-major: by image, then keypoint index.

    Element m is keypoint ``keypoint[m]`` of image ``image[m]`` (an index into the map's
    images), observing point ``point[m]``. Within one point, elements are in image order.
    """

    point: np.ndarray
    image: np.ndarray
    keypoint: np.ndarray

    @classmethod
    def from_point_ids(cls, point_ids: Sequence[np.ndarray]) -> Tracks:
        """Tracks from ``point_ids[i][k]``: the point of keypoint k of image i, or -1."""
        keypoints = [np.flatnonzero(ids >= 0) for ids in point_ids]
        images = [np.full(len(k), i, np.int64) for i, k in enumerate(keypoints)]
        points = [ids[k] for ids, k in zip(point_ids, keypoints, strict=True)]
        return cls(
            point=np.concatenate([np.zeros(0, np.int64), *points]).astype(np.int64),
            image=np.concatenate([np.zeros(0, np.int64), *images]),
            keypoint=np.concatenate([np.zeros(0, np.int64), *keypoints]).astype(np.int64),
        )

    def __len__(self) -> int:
        return len(self.point)


@dataclass(eq=False)
class SceneMap:
    """Everything localization needs; nothing here refers to the mapping images' pixels.

    ``point_ids[name][k]`` is the 3D point observed by keypoint k of image ``name``, or -1.
    ``point_attributes`` holds per-point arrays (observation constraints, errors), aligned
    with ``points3d``. ``learned`` is a whole map of its own, stored in ``learned/``. A
    loaded map's ``features`` are read from its directory on access
    (:class:`~rlocs_core.maps.map_features.MapFeatures`).
    """

    images: list[MapImage]
    features: Mapping[str, Features]
    global_descriptors: np.ndarray
    points3d: np.ndarray
    colors: np.ndarray
    point_ids: dict[str, np.ndarray]
    point_attributes: dict[str, np.ndarray]
    global_state: dict[str, np.ndarray]
    manifest: MapManifest
    recipe_yaml: str = ""
    #: The two-tier retrieval's first descriptors, (N, D) float32 in image order, and their
    #: plugin's fitted state; None for a map built without ``first_global_descriptor``.
    first_global_descriptors: np.ndarray | None = None
    first_global_state: dict[str, np.ndarray] | None = None
    #: The learned escalation step's part (docs/night.md): the same images, poses and global
    #: descriptors, with the learned local feature's keypoints, points and tracks; None
    #: for a map built without one.
    learned: SceneMap | None = None

    @cached_property
    def image_centres(self) -> np.ndarray:
        """(N, 3) the mapping images' camera centres, in image order; computed once (a
        position prior compares every query's with all of them)."""
        return np.stack([image.cam_from_world.center for image in self.images])

    @property
    def has_semantics(self) -> bool:
        """Whether the map was built with a segmenter (and stores per-point label votes)."""
        return self.manifest.segmenter is not None

    def tracks(self) -> Tracks:
        """Every observation of every point, image-major."""
        return Tracks.from_point_ids([self.point_ids[image.name] for image in self.images])

    def point_sources(
        self, mode: Literal["medoid", "all"] = "medoid"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the descriptors for direct 2D-3D matching lie: (image index, keypoint index,
        point), each (M,) int64. ``medoid``: one per point, in point order, the track's medoid
        (``descriptor_source``). ``all``: every track element, image-major."""
        if mode == "medoid":
            source = self.point_attributes[DESCRIPTOR_SOURCE]
            return (source[:, 0].astype(np.int64), source[:, 1].astype(np.int64),
                    np.arange(len(source), dtype=np.int64))
        if mode == "all":
            tracks = self.tracks()
            return tracks.image, tracks.keypoint, tracks.point
        raise ValueError(f"point_descriptors mode must be 'medoid' or 'all', got {mode!r}")

    def descriptors_at(self, image_index: np.ndarray, keypoint_index: np.ndarray) -> np.ndarray:
        """(M, D) float32: descriptor ``keypoint_index[m]`` of image ``image_index[m]``; a
        loaded map reads just those rows."""
        return descriptors_at(self.features, [image.name for image in self.images],
                              image_index, keypoint_index)

    def parts_at(self, image_index: np.ndarray, keypoint_index: np.ndarray) -> np.ndarray | None:
        """(M,) int64: the part (``Features.part``) of keypoint ``keypoint_index[m]`` of image
        ``image_index[m]``; None for features without parts."""
        return parts_at(self.features, [image.name for image in self.images],
                        image_index, keypoint_index)

    def point_descriptors(
        self, mode: Literal["medoid", "all"] = "medoid"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Descriptors for direct 2D-3D matching: (descriptors (M, D) float32, point (M,)
        int64), as laid out by :meth:`point_sources`. Reads them all: localization gathers
        the rows it needs with :meth:`descriptors_at` instead."""
        image, keypoint, point = self.point_sources(mode)
        return self.descriptors_at(image, keypoint), point
