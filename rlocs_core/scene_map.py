"""The map: mapping images with poses, their local features, 3D points and tracks.

On disk it is a kapture directory (sensors, records, trajectories and ``reconstruction/``
keypoints, descriptors, global features, points3d, observations) plus ``rlocs/`` for what
kapture has no slot for. See docs/data-formats.md.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

import kapture
import kapture.io.csv as kcsv
import kapture.io.features as kfeatures
import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.geometry import Camera, Pose
from rlocs_core.outputs import MARKER, write_json, write_text
from rlocs_core.point_attributes import DESCRIPTOR_SOURCE, TRACK_LENGTH
from rlocs_core.sessions import RECORDS_FILE, RecordKey, read_session, trajectories_to_kapture

MAP_FORMAT_VERSION = 2  # 2: cone_aperture_deg, semantic votes, descriptor_source
MANIFEST = Path("rlocs") / "manifest.json"
RECIPE_SNAPSHOT = Path("rlocs") / "recipe.yaml"
GLOBAL_STATE = Path("rlocs") / "global_descriptor_state.npz"
POINT_ATTRIBUTES = Path("rlocs") / "point_attributes.npz"
KEYPOINT_SCORES = Path("rlocs") / "keypoint_scores.npz"
RECONSTRUCTION = Path("reconstruction")
POINTS3D = RECONSTRUCTION / "points3d.txt"
OBSERVATIONS = RECONSTRUCTION / "observations.txt"
# The manifest's record of every other file's size in bytes.
FILES_KEY = "files"
T = TypeVar("T")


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
        # Last, so that the sizes cover every file (and a map without a manifest is unfinished).
        write_json(root / MANIFEST, {"format_version": MAP_FORMAT_VERSION, **self.manifest,
                                     FILES_KEY: _file_sizes(root)})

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
        kcsv.points3d_to_file(str(root / POINTS3D), points)
        observations = kapture.Observations()
        keypoints_type = self.local_feature_type
        for image in self.images:
            ids = self.point_ids[image.name]
            for keypoint_id in np.flatnonzero(ids >= 0):
                observations.add(int(ids[keypoint_id]), keypoints_type, image.name,
                                 int(keypoint_id))
        kcsv.observations_to_file(str(root / OBSERVATIONS), observations)


def _write_array(path: str, array: np.ndarray) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    kfeatures.array_to_file(path, array)


def load_map(root: Path) -> SceneMap:
    """Read a map written by ``SceneMap.save``; a missing, cut or damaged file is an
    ``InputError`` that names it."""
    root = Path(root)
    manifest = _read_manifest(root)
    _check_file_sizes(root, manifest)
    session = read_session(root, require_poses=True, check_images=False)
    images = [
        MapImage(image.name, image.key, image.camera, session.poses[image.name])
        for image in session.images
    ]
    if len(images) != manifest["num_images"]:
        raise _damaged(root, RECORDS_FILE, f"it lists {len(images)} images, the manifest "
                       f"{manifest['num_images']}")
    features = _read_features(root, manifest["local_feature"]["plugin"], images)
    points = _map_file(root, POINTS3D, lambda path: np.asarray(
        kcsv.points3d_from_file(str(path)), np.float64).reshape(-1, 6))
    if len(points) != manifest["num_points"]:
        raise _damaged(root, POINTS3D, f"it holds {len(points)} points, the manifest "
                       f"{manifest['num_points']}")
    point_attributes = _map_file(root, POINT_ATTRIBUTES, _read_npz)
    return SceneMap(
        images=images,
        features=features,
        global_descriptors=_read_global_descriptors(
            root, manifest["global_descriptor"]["plugin"], images),
        points3d=points[:, :3].copy(),
        colors=points[:, 3:6].astype(np.uint8),
        point_ids=_read_observations(root, images, features, point_attributes, len(points)),
        point_attributes=point_attributes,
        global_state=_map_file(root, GLOBAL_STATE, _read_npz),
        manifest=manifest,
        recipe_yaml=_map_file(root, RECIPE_SNAPSHOT, Path.read_text),
    )


def _map_file(root: Path, relative: Path, read: Callable[[Path], T]) -> T:
    """``read(root / relative)``; a missing or unreadable file is an error naming it."""
    path = root / relative
    if not path.is_file():
        raise InputError(f"map {root}: {relative} is missing; rebuild the map with `rlocs map`")
    try:
        return read(path)
    except InputError:
        raise
    except Exception as error:  # numpy, zipfile, json and kapture each fail their own way
        raise _damaged(root, relative, f"{type(error).__name__}: {error}") from None


def _damaged(root: Path, relative: Path, detail: str) -> InputError:
    return InputError(f"map {root}: {relative} is damaged ({detail}); rebuild the map with "
                      "`rlocs map`")


def _disagree(root: Path, first: Path, second: Path, detail: str) -> InputError:
    return InputError(f"map {root}: {first} and {second} disagree ({detail}): one of them is "
                      "damaged; rebuild the map with `rlocs map`")


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def _read_manifest(root: Path) -> dict[str, Any]:
    if not (root / MANIFEST).is_file():
        raise InputError(f"{root} is not an rlocs map: {MANIFEST} is missing; build one with "
                         "`rlocs map`")
    manifest = _map_file(root, MANIFEST, lambda path: json.loads(path.read_text()))
    if not isinstance(manifest, dict):
        raise _damaged(root, MANIFEST, "it is not a JSON object")
    if manifest.get("format_version") != MAP_FORMAT_VERSION:
        raise InputError(f"{root / MANIFEST}: map format {manifest.get('format_version')} is "
                         f"not {MAP_FORMAT_VERSION}; rebuild the map with this version of rlocs")
    try:
        plugins = (manifest["local_feature"]["plugin"], manifest["global_descriptor"]["plugin"])
        counts = (manifest["num_images"], manifest["num_points"])
    except (KeyError, TypeError) as error:
        raise _damaged(root, MANIFEST, f"it lacks {error}") from None
    if not all(isinstance(p, str) for p in plugins) or not all(isinstance(c, int) for c in counts):
        raise _damaged(root, MANIFEST, "its plugin names or counts have the wrong type")
    return manifest


def _check_file_sizes(root: Path, manifest: dict[str, Any]) -> None:
    """Compare every file with the size the manifest recorded: a missing or cut file is
    named before a reader trips over it. (Maps written before sizes were recorded have no
    ``files``; their readers' own checks still apply.)"""
    sizes = manifest.get(FILES_KEY, {})
    if not isinstance(sizes, dict):
        raise _damaged(root, MANIFEST, f"its {FILES_KEY!r} is not a mapping")
    for relative, size in sizes.items():
        path = root / relative
        if not path.is_file():
            raise InputError(f"map {root}: {relative} is missing; rebuild the map with "
                             "`rlocs map`")
        if path.stat().st_size != size:
            raise _damaged(root, Path(relative), f"{path.stat().st_size} bytes where the map "
                           f"recorded {size}: it was cut short or changed")


def _file_sizes(root: Path) -> dict[str, int]:
    """The size of every file of the map but the manifest and the output marker."""
    skip = {MANIFEST, Path(MARKER)}
    return {
        path.relative_to(root).as_posix(): path.stat().st_size
        for path in sorted(root.rglob("*"))
        if path.is_file() and path.relative_to(root) not in skip
    }


def _config_dimension(root: Path, relative: Path, columns: int) -> int:
    """The descriptor size in a kapture features config, read without kapture's ``eval``
    of the dtype field (a map is data, and must not run code)."""

    def read(path: Path) -> int:
        with open(path) as file:
            (line,) = kcsv.table_from_file(file)
        if len(line) != columns or line[1] != "float32" or int(line[2]) < 1:
            raise ValueError(f"expected {columns} fields, float32 and a positive size: {line}")
        return int(line[2])

    return _map_file(root, relative, read)


def _relative(root: Path, full_path: str) -> Path:
    return Path(full_path).relative_to(root)


def _read_features(root: Path, keypoints_type: str, images: list[MapImage]
                   ) -> dict[str, Features]:
    """Keypoints, descriptors and scores of every image, their counts checked to agree."""
    if _config_dimension(root, RECONSTRUCTION / "keypoints" / keypoints_type / "keypoints.txt",
                         3) != 2:
        raise _damaged(root, RECONSTRUCTION / "keypoints" / keypoints_type / "keypoints.txt",
                       "keypoints must have 2 coordinates")
    dimension = _config_dimension(
        root, RECONSTRUCTION / "descriptors" / keypoints_type / "descriptors.txt", 5)
    scores = _map_file(root, KEYPOINT_SCORES, _read_npz)
    features: dict[str, Features] = {}
    for image in images:
        keypoints_file = _relative(root, kfeatures.get_keypoints_fullpath(
            keypoints_type, str(root), image.name))
        descriptors_file = _relative(root, kfeatures.get_descriptors_fullpath(
            keypoints_type, str(root), image.name))
        keypoints = _map_file(root, keypoints_file, lambda path: kfeatures.array_from_file(
            str(path), np.float32, 2))
        descriptors = _map_file(root, descriptors_file, lambda path: kfeatures.array_from_file(
            str(path), np.float32, dimension))
        if len(descriptors) != len(keypoints):
            raise _disagree(root, keypoints_file, descriptors_file,
                            f"{len(keypoints)} keypoints, {len(descriptors)} descriptors")
        if image.name not in scores or scores[image.name].shape != (len(keypoints),):
            raise _disagree(root, keypoints_file, KEYPOINT_SCORES,
                            f"{len(keypoints)} keypoints, not as many scores")
        # The kapture files keep no image size; the image's camera has it.
        size = (image.camera.width, image.camera.height)
        features[image.name] = Features(keypoints, scores[image.name], descriptors,
                                        image_size=size)
    return features


def _read_global_descriptors(root: Path, global_type: str, images: list[MapImage]
                             ) -> np.ndarray:
    dimension = _config_dimension(
        root, RECONSTRUCTION / "global_features" / global_type / "global_features.txt", 4)
    rows = [
        _map_file(root, _relative(root, kfeatures.get_global_features_fullpath(
            global_type, str(root), image.name)),
            lambda path: kfeatures.array_from_file(str(path), np.float32, dimension).reshape(-1))
        for image in images
    ]
    for image, row in zip(images, rows, strict=True):
        if row.shape != (dimension,):
            raise _damaged(root, _relative(root, kfeatures.get_global_features_fullpath(
                global_type, str(root), image.name)), f"{row.size} values, not {dimension}")
    return np.stack(rows).astype(np.float32)


def _read_observations(
    root: Path, images: list[MapImage], features: dict[str, Features],
    point_attributes: dict[str, np.ndarray], num_points: int,
) -> dict[str, np.ndarray]:
    """``point_ids`` per image from observations.txt, every id checked to be in range."""
    point_ids = {image.name: np.full(len(features[image.name]), -1, np.int64) for image in images}
    observations = _map_file(root, OBSERVATIONS, lambda path: kcsv.observations_from_file(
        str(path)))
    count = 0
    for point_id, keypoints_kind in observations.key_pairs():
        for image_name, keypoint_id in observations[point_id, keypoints_kind]:
            ids = point_ids.get(image_name)
            if not (0 <= point_id < num_points and ids is not None and 0 <= keypoint_id < len(ids)):
                raise _damaged(root, OBSERVATIONS, f"point {point_id} is seen by keypoint "
                               f"{keypoint_id} of {image_name!r}, which the map does not have")
            ids[keypoint_id] = point_id
            count += 1
    tracks = point_attributes.get(TRACK_LENGTH)
    if tracks is None or tracks.shape != (num_points,):
        raise _damaged(root, POINT_ATTRIBUTES, f"{TRACK_LENGTH} is not one per point")
    if count != int(tracks.sum()):  # a file cut at a line end still parses
        raise _damaged(root, OBSERVATIONS, f"{count} observations where the tracks hold "
                       f"{int(tracks.sum())}")
    return point_ids
