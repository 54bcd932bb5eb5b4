"""The map: mapping images with poses, their local features, 3D points and tracks.

On disk it is a kapture directory (sensors, records, trajectories and ``reconstruction/``
keypoints, descriptors, global features, points3d, observations) plus ``rlocs/`` for what
kapture has no slot for. See docs/data-formats.md.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import kapture
import kapture.io.csv as kcsv
import kapture.io.features as kfeatures
import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.geometry import Camera, Pose
from rlocs_core.outputs import write_json, write_text
from rlocs_core.point_attributes import DESCRIPTOR_SOURCE
from rlocs_core.sessions import RecordKey, read_session, trajectories_to_kapture

MAP_FORMAT_VERSION = 2  # 2: cone_aperture_deg, semantic votes, descriptor_source
MANIFEST = Path("rlocs") / "manifest.json"
RECIPE_SNAPSHOT = Path("rlocs") / "recipe.yaml"
GLOBAL_STATE = Path("rlocs") / "global_descriptor_state.npz"
POINT_ATTRIBUTES = Path("rlocs") / "point_attributes.npz"
KEYPOINT_SCORES = Path("rlocs") / "keypoint_scores.npz"
RECONSTRUCTION = Path("reconstruction")


@dataclass(frozen=True)
class MapImage:
    """A mapping image: name, record key, intrinsics and known pose."""

    name: str
    key: RecordKey
    camera: Camera
    cam_from_world: Pose


@dataclass(frozen=True)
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


def descriptors_at(
    features: Sequence[Features], image_index: np.ndarray, keypoint_index: np.ndarray
) -> np.ndarray:
    """(M, D) float32: descriptor ``keypoint_index[m]`` of ``features[image_index[m]]``."""
    dimension = features[0].dimension if len(features) else 0
    out = np.empty((len(image_index), dimension), np.float32)
    order = np.argsort(image_index, kind="stable")
    bounds = np.searchsorted(image_index[order], np.arange(len(features) + 1))
    for i, image_features in enumerate(features):
        rows = order[bounds[i] : bounds[i + 1]]
        out[rows] = image_features.descriptors[keypoint_index[rows]]
    return out


@dataclass
class SceneMap:
    """Everything localization needs; nothing here refers to the mapping images' pixels.

    ``point_ids[name][k]`` is the 3D point observed by keypoint k of image ``name``, or -1.
    ``point_attributes`` holds per-point arrays (observation constraints, errors), aligned
    with ``points3d``.
    """

    images: list[MapImage]
    features: dict[str, Features]
    global_descriptors: np.ndarray
    points3d: np.ndarray
    colors: np.ndarray
    point_ids: dict[str, np.ndarray]
    point_attributes: dict[str, np.ndarray]
    global_state: dict[str, np.ndarray]
    manifest: dict[str, Any]
    recipe_yaml: str = ""

    @property
    def local_feature_type(self) -> str:
        return self.manifest["local_feature"]["plugin"]

    @property
    def global_descriptor_type(self) -> str:
        return self.manifest["global_descriptor"]["plugin"]

    @property
    def has_semantics(self) -> bool:
        """Whether the map was built with a segmenter (and stores per-point label votes)."""
        return self.manifest.get("segmenter") is not None

    def tracks(self) -> Tracks:
        """Every observation of every point, image-major."""
        return Tracks.from_point_ids([self.point_ids[image.name] for image in self.images])

    def point_descriptors(
        self, mode: Literal["medoid", "all"] = "medoid"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Descriptors for direct 2D-3D matching: (descriptors (M, D) float32, point (M,) int64).

        ``medoid``: one per point (M = number of points, in point order), the track's
        medoid descriptor (``descriptor_source``). ``all``: every track element's
        descriptor with the point it observes, image-major.
        """
        features = [self.features[image.name] for image in self.images]
        if mode == "medoid":
            source = self.point_attributes[DESCRIPTOR_SOURCE]
            return (descriptors_at(features, source[:, 0], source[:, 1]),
                    np.arange(len(source), dtype=np.int64))
        if mode == "all":
            tracks = self.tracks()
            return descriptors_at(features, tracks.image, tracks.keypoint), tracks.point
        raise ValueError(f"point_descriptors mode must be 'medoid' or 'all', got {mode!r}")

    def save(self, root: Path) -> None:
        """Write the map into the (empty) directory ``root``."""
        root = Path(root)
        (root / "rlocs").mkdir(parents=True, exist_ok=True)
        self._save_session(root)
        self._save_features(root)
        self._save_points(root)
        np.savez(root / GLOBAL_STATE, **self.global_state)
        np.savez(root / POINT_ATTRIBUTES, **self.point_attributes)
        write_text(root / RECIPE_SNAPSHOT, self.recipe_yaml)
        write_json(root / MANIFEST, {"format_version": MAP_FORMAT_VERSION, **self.manifest})

    def _save_session(self, root: Path) -> None:
        sensors = kapture.Sensors()
        records = kapture.RecordsCamera()
        for image in self.images:
            timestamp, sensor_id = image.key
            camera = image.camera
            sensors[sensor_id] = kapture.Camera(
                camera.model, [camera.width, camera.height, *camera.params]
            )
            records[timestamp, sensor_id] = image.name
        trajectories = trajectories_to_kapture({i.key: i.cam_from_world for i in self.images})
        kcsv.kapture_to_dir(
            str(root), kapture.Kapture(sensors=sensors, records_camera=records,
                                       trajectories=trajectories)
        )

    def _save_features(self, root: Path) -> None:
        keypoints_type = self.local_feature_type
        dimension = next(iter(self.features.values())).dimension if self.features else 0
        keypoints = kapture.Keypoints(keypoints_type, np.float32, 2)
        descriptors = kapture.Descriptors(
            keypoints_type, np.float32, dimension, keypoints_type, "L2"
        )
        global_type = self.global_descriptor_type
        global_features = kapture.GlobalFeatures(
            global_type, np.float32, int(self.global_descriptors.shape[1]), "L2"
        )
        for i, image in enumerate(self.images):
            features = self.features[image.name]
            _write_array(kfeatures.get_keypoints_fullpath(keypoints_type, str(root), image.name),
                         features.keypoints.astype(np.float32))
            _write_array(
                kfeatures.get_descriptors_fullpath(keypoints_type, str(root), image.name),
                features.descriptors.astype(np.float32),
            )
            _write_array(
                kfeatures.get_global_features_fullpath(global_type, str(root), image.name),
                self.global_descriptors[i : i + 1].astype(np.float32),
            )
            keypoints.add(image.name)
            descriptors.add(image.name)
            global_features.add(image.name)
        kcsv.keypoints_to_file(
            str(root / RECONSTRUCTION / "keypoints" / keypoints_type / "keypoints.txt"), keypoints
        )
        kcsv.descriptors_to_file(
            str(root / RECONSTRUCTION / "descriptors" / keypoints_type / "descriptors.txt"),
            descriptors,
        )
        kcsv.global_features_to_file(
            str(root / RECONSTRUCTION / "global_features" / global_type / "global_features.txt"),
            global_features,
        )
        # Keypoint scores have no kapture slot; keep them for re-ranking and filtering.
        np.savez(root / KEYPOINT_SCORES,
                 **{image.name: self.features[image.name].scores for image in self.images})

    def _save_points(self, root: Path) -> None:
        points = kapture.Points3d(np.hstack([self.points3d, self.colors.astype(np.float64)]))
        kcsv.points3d_to_file(str(root / RECONSTRUCTION / "points3d.txt"), points)
        observations = kapture.Observations()
        keypoints_type = self.local_feature_type
        for image in self.images:
            ids = self.point_ids[image.name]
            for keypoint_id in np.flatnonzero(ids >= 0):
                observations.add(int(ids[keypoint_id]), keypoints_type, image.name,
                                 int(keypoint_id))
        kcsv.observations_to_file(str(root / RECONSTRUCTION / "observations.txt"), observations)


def _write_array(path: str, array: np.ndarray) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    kfeatures.array_to_file(path, array)


def load_map(root: Path) -> SceneMap:
    """Read a map written by ``SceneMap.save``; errors say which file is missing or bad."""
    root = Path(root)
    manifest_path = root / MANIFEST
    if not manifest_path.is_file():
        raise InputError(f"{root} is not an rlocs map: {MANIFEST} is missing; build one with "
                         "`rlocs map`")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("format_version") != MAP_FORMAT_VERSION:
        raise InputError(f"{manifest_path}: map format {manifest.get('format_version')} is not "
                         f"{MAP_FORMAT_VERSION}; rebuild the map with this version of rlocs")
    session = read_session(root, require_poses=True, check_images=False)
    images = [
        MapImage(image.name, image.key, image.camera, session.poses[image.name])
        for image in session.images
    ]
    keypoints_type = manifest["local_feature"]["plugin"]
    global_type = manifest["global_descriptor"]["plugin"]
    descriptors_config = kcsv.descriptors_config_from_file(
        str(root / RECONSTRUCTION / "descriptors" / keypoints_type / "descriptors.txt")
    )
    global_config = kcsv.global_features_config_from_file(
        str(root / RECONSTRUCTION / "global_features" / global_type / "global_features.txt")
    )
    with np.load(root / KEYPOINT_SCORES) as scores_file:
        scores = {name: scores_file[name] for name in scores_file.files}
    features: dict[str, Features] = {}
    global_rows = []
    for image in images:
        keypoints = kfeatures.image_keypoints_from_file(
            kfeatures.get_keypoints_fullpath(keypoints_type, str(root), image.name), np.float32, 2
        )
        descriptors = kfeatures.image_descriptors_from_file(
            kfeatures.get_descriptors_fullpath(keypoints_type, str(root), image.name),
            np.float32, descriptors_config.dsize,
        )
        features[image.name] = Features(keypoints, scores[image.name], descriptors)
        global_rows.append(kfeatures.image_global_features_from_file(
            kfeatures.get_global_features_fullpath(global_type, str(root), image.name),
            np.float32, global_config.dsize,
        ).reshape(-1))
    points = kcsv.points3d_from_file(str(root / RECONSTRUCTION / "points3d.txt"))
    point_ids = {image.name: np.full(len(features[image.name]), -1, np.int64) for image in images}
    observations = kcsv.observations_from_file(str(root / RECONSTRUCTION / "observations.txt"))
    for point_id, keypoints_kind in observations.key_pairs():
        for image_name, keypoint_id in observations[point_id, keypoints_kind]:
            point_ids[image_name][keypoint_id] = point_id
    with np.load(root / GLOBAL_STATE) as state_file:
        global_state = {key: state_file[key] for key in state_file.files}
    with np.load(root / POINT_ATTRIBUTES) as attributes_file:
        point_attributes = {key: attributes_file[key] for key in attributes_file.files}
    points = np.asarray(points)
    return SceneMap(
        images=images,
        features=features,
        global_descriptors=np.stack(global_rows).astype(np.float32),
        points3d=points[:, :3].astype(np.float64),
        colors=points[:, 3:6].astype(np.uint8),
        point_ids=point_ids,
        point_attributes=point_attributes,
        global_state=global_state,
        manifest=manifest,
        recipe_yaml=(root / RECIPE_SNAPSHOT).read_text(),
    )
