"""Reading images from disk, with one clear error for each way it can go wrong."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from rlocs_core.errors import InputError

if TYPE_CHECKING:
    from rlocs_core.geometry import Camera


# The image is its stored pixels: EXIF orientation is not applied (docs/intrinsics.md,
# "Orientation"). Calibrations (COLMAP, kapture, pycolmap's EXIF reader) and image headers
# describe the stored pixels; OpenCV's default turns a tagged JPEG, and not its intrinsics.
DECODE_FLAGS = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION


def decode_image(data: np.ndarray) -> np.ndarray | None:
    """RGB uint8 pixels of an encoded image, as stored (EXIF orientation ignored); None
    where OpenCV cannot decode it. Every reader of query and mapping images decodes here."""
    image = cv2.imdecode(data, DECODE_FLAGS)
    return None if image is None else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_image(path: Path) -> np.ndarray:
    """RGB uint8 (H, W, 3), the stored pixels (EXIF orientation ignored). Missing, empty,
    unreadable and truncated files raise ``InputError``."""
    if not path.is_file():
        raise InputError(f"image {path} does not exist; check the session's records_camera.txt")
    data = np.fromfile(path, dtype=np.uint8)
    if data.size == 0:  # cv2.imdecode raises its own error on an empty buffer
        raise InputError(f"image {path} is empty (0 bytes); re-copy or replace the file")
    if not looks_complete(data):
        raise InputError(f"image {path} is truncated (its end marker is missing); re-copy the file")
    image = decode_image(data)
    if image is None:
        raise InputError(f"image {path} cannot be decoded as an image; replace the file")
    return image


def check_image_size(pixels: np.ndarray, camera: Camera, path: Path | str) -> None:
    """An ``InputError`` unless the image has the size its camera declares.

    Intrinsics are in pixels of that size: an image scaled after calibration would still
    be localized, confidently and wrongly, so a mismatch is an error, not a warning.
    """
    height, width = pixels.shape[:2]
    if (width, height) != (camera.width, camera.height):
        raise InputError(
            f"image {path} is {width}x{height} pixels, but its camera in sensors.txt is "
            f"{camera.width}x{camera.height}; give sensors.txt the images' size (and "
            "intrinsics scaled to it) or use the images the camera was calibrated for"
        )


def looks_complete(data: np.ndarray) -> bool:
    """OpenCV decodes a cut JPEG or PNG with grey filler and no error; check the end markers."""
    head = data[:8].tobytes()
    if head.startswith(b"\xff\xd8"):  # JPEG: ends with EOI, possibly followed by padding
        return b"\xff\xd9" in data[-1024:].tobytes()
    if head.startswith(b"\x89PNG"):
        return b"IEND" in data[-16:].tobytes()
    return True


def resize_to_max_size(image: np.ndarray, max_size: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The image with its longer side at most ``max_size`` (never enlarged; None: as it is),
    and the (x, y) scale new / old.

    INTER_AREA averages the pixels a target pixel covers (no aliasing). Like every OpenCV
    resize it maps continuous coordinates with pixel centres at i + 0.5 by the plain scale,
    so a point at X in the original is at X * scale in the result, in COLMAP convention.
    """
    height, width = image.shape[:2]
    if max_size is None or max(height, width) <= max_size:
        return image, np.ones(2)
    factor = max_size / max(height, width)
    size = (max(1, round(width * factor)), max(1, round(height * factor)))
    resized = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return resized, np.array([size[0] / width, size[1] / height])
