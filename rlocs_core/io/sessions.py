"""Kapture sessions on disk: cameras, image records and (for mapping) poses."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import kapture
import kapture.io.csv as kcsv
import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.exif import read_exif_file
from rlocs_core.io.images import check_image_size, read_image
from rlocs_core.io.intrinsics import QueryIntrinsics, UnknownCamera, resolve_intrinsics
from rlocs_core.io.names import NameSet

SENSORS_FILE = Path("sensors") / "sensors.txt"
RECORDS_FILE = Path("sensors") / "records_camera.txt"
TRAJECTORIES_FILE = Path("sensors") / "trajectories.txt"
# Rigs: each camera's pose in its rig. A trajectory may give a rig's pose for a timestamp
# instead of its cameras' (kapture's convention); read next to the trajectories file.
RIGS_NAME = "rigs.txt"
RIGS_FILE = Path("sensors") / RIGS_NAME
IMAGES_DIR = Path("sensors") / "records_data"
GNSS_FILE = Path("sensors") / "records_gnss.txt"
# Where ``image_positions`` says positions came from when they are the photos' own.
EXIF_GPS = "the images' EXIF GPS tags"

# A kapture record is keyed by (timestamp, sensor id).
RecordKey = tuple[int, str]


@dataclass(frozen=True)
class SessionImage:
    """One image record of a session; ``camera`` is an ``UnknownCamera`` only in a query
    session read with ``allow_unknown_cameras``."""

    name: str
    key: RecordKey
    path: Path
    camera: Camera | UnknownCamera


@dataclass(frozen=True, eq=False)
class Session:
    """A kapture session: its images in record order and, if known, their poses."""

    root: Path
    images: list[SessionImage]
    poses: dict[str, Pose]


def read_session_image(image: SessionImage) -> np.ndarray:
    """The pixels of a session image, checked against the size its camera declares."""
    pixels = read_image(image.path)
    check_image_size(pixels, image.camera, image.path)
    return pixels


def query_intrinsics(image: SessionImage, pixels: np.ndarray) -> QueryIntrinsics:
    """The intrinsics a query image is localized with (``resolve_intrinsics``): its camera,
    the camera scaled to the image's size, or a prior from the file's EXIF."""
    height, width = pixels.shape[:2]
    camera = image.camera
    if isinstance(camera, UnknownCamera):
        return resolve_intrinsics(None, width, height, read_exif_file(image.path),
                                  str(image.path), (camera.width, camera.height))
    return resolve_intrinsics(camera, width, height, None, f"image {image.path}")


def camera_from_kapture(sensor: kapture.Camera, where: str,
                        allow_unknown: bool = False) -> Camera | UnknownCamera:
    """An rlocs camera from a kapture one; ``where`` (the file) prefixes any error.
    ``allow_unknown``: kapture's ``UNKNOWN_CAMERA, W, H`` gives an ``UnknownCamera``."""
    params = [float(v) for v in sensor.camera_params]
    model = sensor.camera_type.value
    if model == UnknownCamera.model and not allow_unknown:
        raise InputError(f"{where}: camera {model} has no intrinsics; a mapping session "
                         "needs calibrated cameras (only query sessions may leave them out)")
    # Everything downstream divides by focal lengths and allocates by image size, so
    # reject what kapture accepts but no real camera has.
    if len(params) < 2 or not all(math.isfinite(v) for v in params):
        raise InputError(f"{where}: camera {model} has missing or non-finite parameters")
    width, height = params[0], params[1]
    if not (width.is_integer() and height.is_integer() and width > 0 and height > 0):
        raise InputError(f"{where}: camera {model} has width {width:g} and height {height:g}; "
                         "both must be positive whole numbers of pixels")
    if model == UnknownCamera.model:
        return UnknownCamera(int(width), int(height))
    try:
        camera = Camera(model, int(width), int(height), tuple(params[2:]))
    except InputError as error:
        raise InputError(f"{where}: {error}") from None
    if np.any(np.diag(camera.calibration_matrix())[:2] <= 0):
        raise InputError(f"{where}: camera {model} has a focal length <= 0")
    return camera


def pose_from_kapture(pose: kapture.PoseTransform, where: str) -> Pose:
    """A ``cam_from_world`` pose from a kapture one; both parts must be present and finite."""
    rotation, translation = pose.r_raw, pose.t_raw
    if rotation is None or translation is None:
        raise InputError(f"{where}: the pose lacks its rotation or its translation")
    values = np.asarray([*rotation, *translation], np.float64)
    if not np.all(np.isfinite(values)) or np.linalg.norm(values[:4]) < 1e-12:
        raise InputError(f"{where}: the pose {values.tolist()} is not finite or its "
                         "quaternion is zero")
    return Pose.from_quaternion(values[:4], values[4:])


def _parse(root: Path, relative: Path, parser: Callable[[str], Any]) -> Any:
    """Parse one kapture file; any failure becomes an ``InputError`` naming the file."""
    path = root / relative
    try:
        return parser(str(path))
    except Exception as error:  # kapture raises bare ValueErrors, IndexErrors, asserts...
        detail = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
        raise InputError(f"{path} cannot be parsed as kapture ({detail}); check its lines "
                         "against the kapture 1.1 format") from None


def _check_required_files(root: Path, require_poses: bool) -> None:
    if not root.is_dir():
        raise InputError(f"kapture session {root} does not exist")
    required = [SENSORS_FILE, RECORDS_FILE] + ([TRAJECTORIES_FILE] if require_poses else [])
    for relative in required:
        if not (root / relative).is_file():
            raise InputError(
                f"kapture session {root} has no {relative}"
                + ("; a mapping session needs known poses" if relative == TRAJECTORIES_FILE else "")
            )


def read_session(root: Path, require_poses: bool, check_images: bool = True,
                 allow_unknown_cameras: bool = False) -> Session:
    """Read a kapture session. Errors name the file at fault.

    With ``check_images`` every listed image file must exist (a map keeps no images);
    with ``allow_unknown_cameras`` (query sessions) a camera may be ``UNKNOWN_CAMERA``.
    """
    root = Path(root)
    _check_required_files(root, require_poses)
    sensors = _parse(root, SENSORS_FILE, kcsv.sensors_from_file)
    records = _parse(root, RECORDS_FILE, kcsv.records_camera_from_file)
    trajectories = (_camera_trajectories(root / TRAJECTORIES_FILE)
                    if require_poses else None)
    cameras: dict[str, Camera] = {}
    images: list[SessionImage] = []
    poses: dict[str, Pose] = {}
    names, lines = NameSet(), _record_lines(root / RECORDS_FILE)
    for timestamp, sensor_id, name in kapture.flatten(records, is_sorted=True):
        # Before the name makes a path: a name may not lead out of records_data.
        names.add(name, f"{root / RECORDS_FILE}:{_next_line(lines, name)}")
        if sensor_id not in cameras:
            cameras[sensor_id] = _camera(root, sensors.get(sensor_id), sensor_id, name,
                                         allow_unknown_cameras)
        path = root / IMAGES_DIR / name
        if check_images and not path.is_file():
            raise InputError(f"image {path} listed in {root / RECORDS_FILE} does not exist")
        images.append(SessionImage(name, (timestamp, sensor_id), path, cameras[sensor_id]))
        if trajectories is not None:
            poses[name] = _pose(root, trajectories, (timestamp, sensor_id), name)
    if not images:
        raise InputError(f"kapture session {root} has no images in {RECORDS_FILE}")
    return Session(root, images, poses)


def _record_lines(path: Path) -> dict[str, list[int]]:
    """The line numbers of each image name in a records file, for the error messages
    (kapture's reader keeps none)."""
    lines: dict[str, list[int]] = {}
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        fields = [field.strip() for field in line.split(",")]
        if len(fields) >= 3 and not line.lstrip().startswith("#"):
            lines.setdefault(fields[2], []).append(number)
    return lines


def _next_line(lines: dict[str, list[int]], name: str) -> str:
    """The line of ``name``'s next occurrence ("?" where it cannot be told)."""
    numbers = lines.get(name, [])
    return str(numbers.pop(0)) if numbers else "?"


def _camera(root: Path, sensor: Any, sensor_id: str, name: str,
            allow_unknown: bool) -> Camera | UnknownCamera:
    if not isinstance(sensor, kapture.Camera):
        raise InputError(f"{root / RECORDS_FILE}: {name} names sensor {sensor_id!r}, "
                         f"which {SENSORS_FILE} does not define as a camera")
    return camera_from_kapture(sensor, f"{root / SENSORS_FILE}: sensor {sensor_id!r}",
                               allow_unknown)


def _pose(root: Path, trajectories: kapture.Trajectories, key: RecordKey, name: str) -> Pose:
    path = root / TRAJECTORIES_FILE
    if key not in trajectories:
        rigs = path.with_name(RIGS_NAME)
        raise InputError(
            f"{path} has no pose for image {name} (timestamp {key[0]}, sensor {key[1]}), "
            + (f"nor has a rig of {rigs} that holds sensor {key[1]} a pose then"
               if rigs.is_file() else
               f"and there is no {rigs}: where the poses are a rig's, give each camera's "
               "place in the rig there"))
    return pose_from_kapture(trajectories[key], f"{path}: image {name}")


def _camera_trajectories(path: Path, rigs: Path | None = None) -> kapture.Trajectories:
    """The trajectories of ``path`` with every rig pose replaced by its cameras' poses
    (kapture's ``rigs_remove``: a camera's pose is its place in the rig composed with the
    rig's pose), the rigs read from ``rigs``, else from ``rigs.txt`` beside ``path``."""
    trajectories = _parse(path.parent, Path(path.name), kcsv.trajectories_from_file)
    rigs = path.with_name(RIGS_NAME) if rigs is None else rigs
    if not rigs.is_file():
        return trajectories
    return kapture.rigs_remove(trajectories, _parse(rigs.parent, Path(rigs.name),
                                                    kcsv.rigs_from_file))


def read_rigs(root: Path) -> dict[str, tuple[str, Pose]]:
    """Each rig camera's rig and ``cam_from_rig`` (kapture's ``sensors/rigs.txt``: a sensor's
    pose in its rig), by sensor id; {} without the file."""
    if not (Path(root) / RIGS_FILE).is_file():
        return {}
    rigs = _parse(Path(root), RIGS_FILE, kcsv.rigs_from_file)
    return {sensor: (rig, Pose.from_quaternion(np.asarray(pose.r_raw), np.asarray(pose.t_raw)))
            for rig, sensors in rigs.items() for sensor, pose in sensors.items()}


def read_trajectories(path: Path, rigs: Path | None = None) -> dict[RecordKey, Pose]:
    """A kapture trajectories file as {(timestamp, sensor id): cam_from_world}, rig poses
    given as their cameras' (``rigs``, else the ``rigs.txt`` beside the file)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"trajectories file {path} does not exist")
    trajectories = _camera_trajectories(path, rigs)
    return {
        (timestamp, sensor_id): pose_from_kapture(
            pose, f"{path}: timestamp {timestamp}, sensor {sensor_id}")
        for timestamp, sensor_id, pose in kapture.flatten(trajectories, is_sorted=True)
    }


def trajectories_to_kapture(poses: dict[RecordKey, Pose]) -> kapture.Trajectories:
    """Poses keyed by record as kapture trajectories (for writing)."""
    trajectories = kapture.Trajectories()
    for (timestamp, sensor_id), pose in poses.items():
        trajectories[timestamp, sensor_id] = kapture.PoseTransform(
            r=pose.quaternion.tolist(), t=pose.translation.tolist()
        )
    return trajectories


def read_gnss_records(root: Path) -> dict[int, tuple[float, float, float]]:
    """A session's kapture GNSS records (``sensors/records_gnss.txt``, WGS84) as {timestamp:
    (latitude, longitude, altitude in metres)}, the first device's where several share a
    timestamp; {} without the file."""
    if not (Path(root) / GNSS_FILE).is_file():
        return {}
    records = _parse(Path(root), GNSS_FILE, kcsv.records_gnss_from_file)
    positions: dict[int, tuple[float, float, float]] = {}
    for timestamp, _, record in kapture.flatten(records, is_sorted=True):
        values = (float(record.y), float(record.x), float(record.z))
        if not all(math.isfinite(v) for v in values) or abs(values[0]) > 90:
            raise InputError(f"{Path(root) / GNSS_FILE}: timestamp {timestamp} has latitude "
                             f"{values[0]}, longitude {values[1]}, altitude {values[2]}; "
                             "x, y, z must be WGS84 longitude, latitude (degrees) and altitude")
        positions.setdefault(timestamp, values)
    return positions


def image_positions(session: Session) -> tuple[dict[str, tuple[float, float, float]], str]:
    """The WGS84 (latitude, longitude, altitude) of a session's images by name, and where
    they were read: the session's GNSS records (``records_gnss.txt``, by timestamp), else
    its photos' EXIF GPS tags; ({}, "") where neither has any."""
    records = read_gnss_records(session.root)
    named = {image.name: records[image.key[0]] for image in session.images
             if image.key[0] in records}
    if named:
        return named, str(session.root / GNSS_FILE)
    named = exif_positions(session.images)
    return named, EXIF_GPS if named else ""


def exif_positions(images: list[SessionImage]) -> dict[str, tuple[float, float, float]]:
    """The EXIF GPS position (latitude, longitude, altitude) of each image that has one, by
    name: phones write it into their photos (a PNG has none)."""
    positions = {}
    for image in images:
        gps = read_exif_file(image.path).gps
        if gps is not None:
            positions[image.name] = gps
    return positions
