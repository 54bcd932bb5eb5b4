"""Kapture sessions on disk: cameras, image records and (for mapping) poses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import kapture
import kapture.io.csv as kcsv

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose

SENSORS_FILE = Path("sensors") / "sensors.txt"
RECORDS_FILE = Path("sensors") / "records_camera.txt"
TRAJECTORIES_FILE = Path("sensors") / "trajectories.txt"
IMAGES_DIR = Path("sensors") / "records_data"

# A kapture record is keyed by (timestamp, sensor id).
RecordKey = tuple[int, str]


@dataclass(frozen=True)
class SessionImage:
    """One image record of a session."""

    name: str
    key: RecordKey
    path: Path
    camera: Camera


@dataclass(frozen=True)
class Session:
    """A kapture session: its images in record order and, if known, their poses."""

    root: Path
    images: list[SessionImage]
    poses: dict[str, Pose]


def camera_from_kapture(sensor: kapture.Camera, where: str) -> Camera:
    params = [float(v) for v in sensor.camera_params]
    model = sensor.camera_type.value
    try:
        return Camera(model, int(params[0]), int(params[1]), tuple(params[2:]))
    except InputError as error:
        raise InputError(f"{where}: {error}") from None


def read_session(root: Path, require_poses: bool, check_images: bool = True) -> Session:
    """Read a kapture session. Errors name the file at fault.

    With ``check_images`` every listed image file must exist (a map keeps no images).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"kapture session {root} does not exist")
    required = [SENSORS_FILE, RECORDS_FILE] + ([TRAJECTORIES_FILE] if require_poses else [])
    for relative in required:
        if not (root / relative).is_file():
            raise InputError(
                f"kapture session {root} has no {relative}"
                + ("; a mapping session needs known poses" if relative == TRAJECTORIES_FILE else "")
            )
    try:
        sensors = kcsv.sensors_from_file(str(root / SENSORS_FILE))
        records = kcsv.records_camera_from_file(str(root / RECORDS_FILE))
        trajectories = (
            kcsv.trajectories_from_file(str(root / TRAJECTORIES_FILE)) if require_poses else None
        )
    except Exception as error:  # kapture raises bare ValueErrors on malformed lines
        raise InputError(f"kapture session {root}: cannot parse its files: {error}") from None

    images: list[SessionImage] = []
    poses: dict[str, Pose] = {}
    for timestamp, sensor_id, name in kapture.flatten(records, is_sorted=True):
        sensor = sensors.get(sensor_id)
        if not isinstance(sensor, kapture.Camera):
            raise InputError(f"{root / RECORDS_FILE}: {name} names sensor {sensor_id!r}, "
                             f"which {SENSORS_FILE} does not define as a camera")
        camera = camera_from_kapture(sensor, str(root / SENSORS_FILE))
        path = root / IMAGES_DIR / name
        if check_images and not path.is_file():
            raise InputError(f"image {path} listed in {root / RECORDS_FILE} does not exist")
        images.append(SessionImage(name, (timestamp, sensor_id), path, camera))
        if trajectories is not None:
            if (timestamp, sensor_id) not in trajectories:
                raise InputError(
                    f"{root / TRAJECTORIES_FILE} has no pose for image {name} "
                    f"(timestamp {timestamp}, sensor {sensor_id})"
                )
            pose = trajectories[timestamp, sensor_id]
            poses[name] = Pose.from_quaternion(pose.r_raw, pose.t_raw)
    if not images:
        raise InputError(f"kapture session {root} has no images in {RECORDS_FILE}")
    return Session(root, images, poses)


def read_trajectories(path: Path) -> dict[RecordKey, Pose]:
    """A kapture trajectories file as {(timestamp, sensor id): cam_from_world}."""
    if not Path(path).is_file():
        raise InputError(f"trajectories file {path} does not exist")
    try:
        trajectories = kcsv.trajectories_from_file(str(path))
    except Exception as error:
        raise InputError(f"trajectories file {path} cannot be parsed: {error}") from None
    return {
        (timestamp, sensor_id): Pose.from_quaternion(pose.r_raw, pose.t_raw)
        for timestamp, sensor_id, pose in kapture.flatten(trajectories, is_sorted=True)
    }


def trajectories_to_kapture(poses: dict[RecordKey, Pose]) -> kapture.Trajectories:
    trajectories = kapture.Trajectories()
    for (timestamp, sensor_id), pose in poses.items():
        trajectories[timestamp, sensor_id] = kapture.PoseTransform(
            r=pose.quaternion.tolist(), t=pose.translation.tolist()
        )
    return trajectories
