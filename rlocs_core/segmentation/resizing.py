"""Resizing images into a segmentation network and its label maps back out."""

from __future__ import annotations

import cv2
import numpy as np


def fit_max_size(width: int, height: int, max_size: int, multiple: int) -> tuple[int, int]:
    """(width, height) scaled so the longer side is at most ``max_size`` (never enlarged),
    each side rounded to a multiple of ``multiple`` (a network's total stride), at least
    ``multiple``."""
    factor = min(1.0, max_size / max(width, height))
    return tuple(max(multiple, round(side * factor / multiple) * multiple)
                 for side in (width, height))  # type: ignore[return-value]


def resize_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An RGB uint8 image resized to ``size`` (width, height); grey images become RGB.

    Shrinking averages the covered pixels (INTER_AREA, like PIL's antialiased bilinear that
    the reference implementations resize with); enlarging is bilinear.
    """
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=-1)
    height, width = image.shape[:2]
    if (width, height) == tuple(size):
        return np.ascontiguousarray(image)
    shrinking = size[0] <= width and size[1] <= height
    return cv2.resize(image, tuple(size),
                      interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def resize_labels(labels: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A label map resized to ``size`` (width, height) by nearest neighbour, sampled at pixel
    centres (PIL's NEAREST; OpenCV's plain INTER_NEAREST shifts by half a pixel)."""
    if labels.shape[1::-1] == tuple(size):
        return labels
    return cv2.resize(labels, tuple(size), interpolation=cv2.INTER_NEAREST_EXACT)
