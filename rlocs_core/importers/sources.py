"""Reading what users download: required files, intrinsics lists, NVM camera sections.

Every failure is an ``InputError`` that names the file (and line) and what the dataset's
own layout expects there.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.names import NameSet, check_name


def require_file(root: Path, relative: str | Path, what: str) -> Path:
    """``root/relative``, which must be a file: ``what`` says where it comes from."""
    path = Path(root) / relative
    if not path.is_file():
        raise InputError(f"{path} is missing: {what}")
    return path


def require_dir(root: Path, relative: str | Path, what: str) -> Path:
    """``root/relative``, which must be a directory."""
    path = Path(root) / relative
    if not path.is_dir():
        raise InputError(f"{path} is missing: {what}")
    return path


def data_lines(path: Path, skip: int = 0) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of each non-empty, non-comment line after the first ``skip``."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{path} cannot be read as text ({error})") from None
    for number, line in enumerate(text.splitlines()[skip:], start=skip + 1):
        fields = line.split()
        if fields and not fields[0].startswith("#"):
            yield number, fields


def floats(path: Path, number: int, values: list[str], what: str) -> list[float]:
    """Parse ``values`` as finite floats; ``what`` names the fields in the error."""
    try:
        parsed = [float(v) for v in values]
    except ValueError:
        raise InputError(f"{path}:{number}: {what} must be numbers, got "
                         f"{' '.join(values)!r}") from None
    if not np.all(np.isfinite(parsed)):
        raise InputError(f"{path}:{number}: {what} are not finite: {' '.join(values)}")
    return parsed


def camera_from_fields(path: Path, number: int, fields: list[str]) -> Camera:
    """A camera from COLMAP's ``MODEL WIDTH HEIGHT PARAMS...`` fields."""
    if len(fields) < 3:
        raise InputError(f"{path}:{number}: expected MODEL WIDTH HEIGHT PARAMS..., got "
                         f"{' '.join(fields)!r}")
    size = floats(path, number, fields[1:3], "the width and height")
    if not all(v.is_integer() and v > 0 for v in size):
        raise InputError(f"{path}:{number}: width and height must be positive whole numbers")
    params = floats(path, number, fields[3:], "the camera parameters")
    try:
        return Camera(fields[0], int(size[0]), int(size[1]), tuple(params))
    except InputError as error:
        raise InputError(f"{path}:{number}: {error}") from None


def read_intrinsics_list(path: Path) -> dict[str, Camera]:
    """A ``NAME MODEL WIDTH HEIGHT PARAMS...`` list (Aachen's ``*_with_intrinsics.txt``)."""
    cameras: dict[str, Camera] = {}
    names = NameSet()
    for number, fields in data_lines(path):
        names.add(fields[0], f"{path}:{number}")
        cameras[fields[0]] = camera_from_fields(path, number, fields[1:])
    if not cameras:
        raise InputError(f"{path} lists no images")
    return cameras


@dataclass(frozen=True, eq=False)
class NvmCamera:
    """One camera of an NVM model: ``name f qw qx qy qz cx cy cz k 0``."""

    name: str
    focal: float
    pose: Pose  # cam_from_world: NVM stores R (world to camera) and the camera centre C
    radial: float  # VisualSfM's undistortion coefficient (see ``simple_radial``)

    def simple_radial(self, width: int, height: int) -> Camera:
        """COLMAP's SIMPLE_RADIAL for an image of this size, principal point at the centre.

        VisualSfM's coefficient undistorts measured points, COLMAP's distorts ideal ones;
        to first order one is the other's negative, which is what COLMAP's and kapture's
        NVM readers use.
        """
        return Camera("SIMPLE_RADIAL", width, height,
                      (self.focal, width / 2.0, height / 2.0, -self.radial))


def read_nvm_cameras(path: Path) -> list[NvmCamera]:
    """The cameras of the first model of an ``NVM_V3`` file (points are not read)."""
    lines = data_lines(path)
    header_number, header = next(lines, (0, []))
    if not header or header[0] != "NVM_V3":
        raise InputError(f"{path}: not an NVM file (the first line must start with NVM_V3)")
    count_number, count = next(lines, (header_number, []))
    if len(count) != 1 or not count[0].isdigit():
        raise InputError(f"{path}:{count_number}: expected the number of cameras")
    cameras = []
    for _ in range(int(count[0])):
        number, fields = next(lines, (0, []))
        if len(fields) < 10:
            raise InputError(f"{path}:{number or 'end'}: expected a camera line "
                             "'NAME FOCAL QW QX QY QZ CX CY CZ RADIAL 0'")
        check_name(fields[0], f"{path}:{number}")
        values = floats(path, number, fields[1:10], "the focal, quaternion, centre and "
                        "distortion")
        rotation = Pose.from_quaternion(np.asarray(values[1:5]), np.zeros(3)).rotation
        centre = np.asarray(values[5:8])
        cameras.append(NvmCamera(fields[0], values[0], Pose(rotation, -rotation @ centre),
                                 values[8]))
    return cameras

