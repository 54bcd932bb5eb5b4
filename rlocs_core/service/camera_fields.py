"""The camera of an upload, from the form fields ``model``, ``width``, ``height``, ``params``.

``params`` is a JSON list (``[1379.7, 1382.1, 760.6, 503.7]``) or the same numbers separated
by commas or spaces (as in a kapture ``sensors.txt`` line), in COLMAP's order for the model.
Both are read the same way (brackets dropped, split at commas and spaces), so that ``nan``
or ``inf`` is reported as a non-finite value whichever way it is written.

``model`` and ``params`` come together or not at all: without them the camera is unknown and
its focal length is estimated (docs/intrinsics.md). ``width`` and ``height`` default to the
image's size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rlocs_core.geometry import CAMERA_MODEL_NUM_PARAMS, Camera
from rlocs_core.io.intrinsics import UnknownCamera
from rlocs_core.service.errors import field_error

MAX_SIDE_PX = 100_000  # a bound on width and height that no camera reaches


@dataclass(frozen=True)
class CameraFields:
    """The camera form fields as sent; None where a field was left out."""

    model: str | None
    width: int | None
    height: int | None
    params: str | None

    def check(self) -> None:
        """A 422 for what is wrong before the image is read: one of model and params
        without the other, or a size out of range."""
        for given, missing in (("model", "params"), ("params", "model")):
            if getattr(self, given) is not None and getattr(self, missing) is None:
                raise field_error(missing, f"{missing} is required with {given}; give both, or "
                                  "leave model and params out to have the focal length "
                                  "estimated", code="missing_field")
        for field in ("width", "height"):
            value = getattr(self, field)
            if value is not None and not 0 < value <= MAX_SIDE_PX:
                raise field_error(field, f"{field} is {value}; give the image's {field} in "
                                  f"pixels (1 to {MAX_SIDE_PX}), or leave it out")

    def camera(self, image_width: int, image_height: int) -> Camera | UnknownCamera:
        """The camera (the image's size where none is given), or an ``UnknownCamera``."""
        width = image_width if self.width is None else self.width
        height = image_height if self.height is None else self.height
        if self.model is None:
            return UnknownCamera(width, height)
        return parse_camera(self.model, width, height, self.params or "")


def parse_camera(model: str, width: int, height: int, params: str) -> Camera:
    """A ``Camera``, or a 422 ``RequestError`` naming the field at fault."""
    name = model.strip().upper()
    if name not in CAMERA_MODEL_NUM_PARAMS:
        raise field_error("model", f"camera model {_clip(model)!r} is not supported; use one of "
                          f"{', '.join(CAMERA_MODEL_NUM_PARAMS)} (kapture/COLMAP names)")
    for field, value in (("width", width), ("height", height)):
        if not 0 < value <= MAX_SIDE_PX:
            raise field_error(field, f"{field} is {value}; give the image's {field} in pixels "
                              f"(1 to {MAX_SIDE_PX})")
    values = parse_numbers(params)
    expected = CAMERA_MODEL_NUM_PARAMS[name]
    if len(values) != expected:
        raise field_error("params", f"camera model {name} takes {expected} parameters in "
                          f"COLMAP's order, got {len(values)}")
    for index, value in enumerate(values):
        if not math.isfinite(value):
            raise field_error("params", f"params[{index}] is {value}: every intrinsic must be "
                              "a finite number")
    camera = Camera(name, width, height, tuple(values))
    if np.any(np.diag(camera.calibration_matrix())[:2] <= 0):
        raise field_error("params", f"camera model {name}: the focal length must be positive")
    return camera


def parse_numbers(text: str, field: str = "params",
                  example: str = "[256, 256, 160, 120] (fx, fy, cx, cy for PINHOLE) or "
                                 "256,256,160,120") -> list[float]:
    """Numbers separated by commas and/or spaces, optionally inside [ ]; a 422 naming
    ``field`` (with an ``example``) where they are not."""
    text = text.strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    parts = text.replace(",", " ").split()
    if not parts:
        raise field_error(field, f"{field} is empty; give it, e.g. {example}",
                          code="missing_field")
    try:
        return [float(part) for part in parts]
    except ValueError:
        raise field_error(field, f"{field} {_clip(text)!r} is not a list of numbers; write "
                          f"e.g. {example}") from None


def _clip(text: str, length: int = 60) -> str:
    return text if len(text) <= length else text[:length] + "..."
