"""The EXIF tags a focal-length prior needs, read from a JPEG's header, and written into one
(for tests and benchmarks that make phone-like photos).

Pillow reads the header only (no pixels are decoded). A missing or damaged EXIF block is no
EXIF: a photo whose metadata was stripped or mangled is still a photo, localized with the
default field of view (docs/intrinsics.md).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

from PIL import Image

EXIF_IFD = 0x8769
MAKE, MODEL, ORIENTATION = 0x010F, 0x0110, 0x0112
FOCAL_LENGTH, FOCAL_LENGTH_35MM = 0x920A, 0xA405
# The APP1 segment (and so the EXIF block) is at most 64 KiB and comes first in a JPEG.
HEADER_BYTES = 1 << 17


@dataclass(frozen=True)
class ExifCamera:
    """What a photo's EXIF says about its camera; None where a tag is absent or unusable."""

    make: str | None = None
    model: str | None = None
    focal_length_mm: float | None = None
    focal_length_35mm: float | None = None
    orientation: int | None = None

    def to_json(self) -> dict[str, object]:
        return {"make": self.make, "model": self.model, "focal_length_mm": self.focal_length_mm,
                "focal_length_35mm": self.focal_length_35mm, "orientation": self.orientation}


def read_exif(data: bytes) -> ExifCamera:
    """The camera tags of an encoded image (its first bytes suffice); empty where there are
    none or they cannot be read."""
    try:
        with Image.open(io.BytesIO(data)) as image:
            tags = image.getexif()
            sub = tags.get_ifd(EXIF_IFD)
    except Exception:  # Pillow raises many kinds on damaged metadata
        return ExifCamera()
    return ExifCamera(make=_text(tags.get(MAKE)), model=_text(tags.get(MODEL)),
                      focal_length_mm=_positive(sub.get(FOCAL_LENGTH)),
                      focal_length_35mm=_positive(sub.get(FOCAL_LENGTH_35MM)),
                      orientation=_orientation(tags.get(ORIENTATION)))


def read_exif_file(path: Path) -> ExifCamera:
    """``read_exif`` of an image file's header."""
    with Path(path).open("rb") as file:
        return read_exif(file.read(HEADER_BYTES))


def with_exif(jpeg: bytes, camera: ExifCamera) -> bytes:
    """``jpeg`` with an EXIF block holding ``camera``'s tags, its pixel data unchanged (any
    EXIF block it had is left in place, after the new one, which readers take first)."""
    if not jpeg.startswith(b"\xff\xd8"):
        raise ValueError("with_exif writes into JPEG data only")
    tags = Image.Exif()
    for tag, value in ((MAKE, camera.make), (MODEL, camera.model),
                       (ORIENTATION, camera.orientation)):
        if value is not None:
            tags[tag] = value
    sub = tags.get_ifd(EXIF_IFD)
    if camera.focal_length_mm is not None:
        sub[FOCAL_LENGTH] = camera.focal_length_mm
    if camera.focal_length_35mm is not None:
        sub[FOCAL_LENGTH_35MM] = round(camera.focal_length_35mm)
    payload = tags.tobytes()  # starts with b"Exif\0\0"
    segment = b"\xff\xe1" + (len(payload) + 2).to_bytes(2, "big") + payload
    return jpeg[:2] + segment + jpeg[2:]


def _text(value: object) -> str | None:
    if not isinstance(value, str):
        return None
    text = value.strip("\x00 ").strip()
    return text or None


def _positive(value: object) -> float | None:
    try:
        number = float(value)  # IFDRational and int alike
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return number if math.isfinite(number) and number > 0 else None


def _orientation(value: object) -> int | None:
    return value if isinstance(value, int) and 1 <= value <= 8 else None
