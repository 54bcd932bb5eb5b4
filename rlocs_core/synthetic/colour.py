"""sRGB <-> linear colour conversions shared by texturing, rendering and relighting.

Textures are authored in sRGB (where colours are intuitive), lighting is computed in linear
radiance (where it is additive), and images are written in sRGB again.
"""

from __future__ import annotations

import cv2
import numpy as np


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """Convert sRGB values in [0, 1] to linear values in [0, 1] (float32)."""
    x = np.clip(np.asarray(srgb, dtype=np.float32), 0.0, 1.0)
    # cv2.pow is several times faster than numpy's float32 power on the large texture arrays.
    return np.where(x <= 0.04045, x / 12.92, cv2.pow((x + 0.055) / 1.055, 2.4)).astype(np.float32)


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Encode linear values (clipped to [0, 1]) as 8-bit sRGB."""
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)
