"""The uploaded image: its bytes under the limit, its header read before any decoding, and
its pixels decoded as ``rlocs localize`` decodes a file (OpenCV, RGB uint8).

Only JPEG and PNG are accepted: their headers give the size before decoding, so an image
over the pixel limit (a decompression bomb) is refused without allocating it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from fastapi import UploadFile

from rlocs_core.geometry import Camera
from rlocs_core.io.exif import read_exif
from rlocs_core.io.images import (  # one definition of "complete" and of decoding
    decode_image,
    looks_complete,
)
from rlocs_core.io.intrinsics import (
    QueryIntrinsics,
    UnknownCamera,
    is_scaled_size,
    resolve_intrinsics,
)
from rlocs_core.service.errors import RequestError, field_error

IMAGE_FIELD = "image"
_CHUNK = 1 << 16
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8)}


@dataclass(frozen=True)
class ImageHeader:
    format: str
    width: int
    height: int


async def read_upload(upload: UploadFile, max_bytes: int) -> bytes:
    """The file's bytes; a 413 as soon as more than ``max_bytes`` have been read."""
    chunks, size = [], 0
    while chunk := await upload.read(_CHUNK):
        size += len(chunk)
        if size > max_bytes:
            raise too_large(f"the image is larger than the limit of {max_bytes} bytes; "
                            "send a smaller JPEG (or ask the operator for a larger "
                            "--max-image-bytes)")
        chunks.append(chunk)
    if size == 0:
        raise field_error(IMAGE_FIELD, "the image file is empty", code="missing_field")
    return b"".join(chunks)


def too_large(message: str) -> RequestError:
    return RequestError(413, "too_large", IMAGE_FIELD, message)


def read_header(data: bytes, max_pixels: int) -> ImageHeader:
    """Format and size from the header alone; 415 for what is not a JPEG or PNG, 422 for a
    damaged one, 413 over ``max_pixels``."""
    if data.startswith(b"\xff\xd8"):
        header = _jpeg_header(data)
    elif data.startswith(b"\x89PNG\r\n\x1a\n"):
        header = _png_header(data)
    else:
        raise RequestError(415, "not_an_image", IMAGE_FIELD,
                           f"the upload is not a JPEG or PNG image (it starts with "
                           f"{data[:8]!r}); send a .jpg or .png photo")
    if header.width * header.height > max_pixels:
        raise too_large(f"the image is {header.width}x{header.height} pixels, more than the "
                        f"limit of {max_pixels}; downscale it (and its intrinsics)")
    return header


def decode(data: bytes, header: ImageHeader) -> np.ndarray:
    """RGB uint8 pixels, decoded as ``rlocs_core.io.images.read_image`` decodes a file: the
    stored pixels, EXIF orientation ignored, so they have the header's size."""
    array = np.frombuffer(data, np.uint8)
    if not looks_complete(array):
        raise _damaged(f"the {header.format} is truncated (its end marker is missing): the "
                       "upload was cut short; send the whole file")
    image = decode_image(array)
    if image is None:
        raise _damaged(f"the {header.format} cannot be decoded; it is damaged")
    return image


def upload_intrinsics(pixels: np.ndarray, camera: Camera | UnknownCamera,
                      data: bytes) -> QueryIntrinsics:
    """The intrinsics to localize the upload with (``resolve_intrinsics``): the camera
    fields' camera, scaled where the image is another size of the same aspect ratio, or a
    prior from the upload's EXIF. Another size is a 422 naming the field."""
    height, width = pixels.shape[:2]
    unknown = isinstance(camera, UnknownCamera)
    declared = (camera.width, camera.height)
    if declared != (width, height) and (unknown or not is_scaled_size(declared, width, height)):
        field = "width" if camera.width != width else "height"
        raise field_error(field, f"the image is {width}x{height} pixels but the camera fields "
                          f"say {camera.width}x{camera.height}; give the image's own size (or "
                          "leave width and height out), with intrinsics for that size or "
                          "for a size of the same aspect ratio")
    if unknown:
        return resolve_intrinsics(None, width, height, read_exif(data), "the upload")
    return resolve_intrinsics(camera, width, height, None, "the upload")


def _damaged(message: str) -> RequestError:
    return field_error(IMAGE_FIELD, message, code="damaged_image")


def _jpeg_header(data: bytes) -> ImageHeader:
    """Walk the markers to the first start-of-frame, which holds height and width."""
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            raise _damaged(f"the JPEG has no marker at byte {at}; it is damaged")
        marker = data[at + 1]
        if marker == 0xFF or marker in _JPEG_STANDALONE:  # fill byte, or no length field
            at += 1 if marker == 0xFF else 2
            continue
        if marker in _JPEG_SOF:
            if at + 9 > len(data):
                break
            height = int.from_bytes(data[at + 5:at + 7], "big")
            width = int.from_bytes(data[at + 7:at + 9], "big")
            if width == 0 or height == 0:
                raise _damaged(f"the JPEG declares a {width}x{height} image")
            return ImageHeader("JPEG", width, height)
        if marker in (0xDA, 0xD9):  # start of scan or end of image before any frame
            raise _damaged("the JPEG has no frame header; it is damaged")
        at += 2 + int.from_bytes(data[at + 2:at + 4], "big")
    raise _damaged("the JPEG ends before its frame header: the upload was cut short")


def _png_header(data: bytes) -> ImageHeader:
    """The IHDR chunk, which must come first, holds width and height."""
    if len(data) < 24:
        raise _damaged("the PNG ends before its header: the upload was cut short")
    if data[12:16] != b"IHDR":
        raise _damaged("the PNG does not start with its IHDR header; it is damaged")
    width = int.from_bytes(data[16:20], "big")
    height = int.from_bytes(data[20:24], "big")
    if width == 0 or height == 0:
        raise _damaged(f"the PNG declares a {width}x{height} image")
    return ImageHeader("PNG", width, height)
