"""The renderer's pinhole camera, in the COLMAP / OpenCV conventions (poses: geometry.Pose).

* Camera frame: x right, y down, z forward (the camera looks along +z).
* Pixel centres: the centre of the top-left pixel is (0.5, 0.5), so pixel (row i, col j) is
  the ray ``K^-1 [j + 0.5, i + 0.5, 1]``.
* Poses are world-to-camera (``cam_from_world``): ``x_cam = R x_world + t``; quaternions are
  (w, x, y, z) with w >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """kapture/COLMAP ``PINHOLE`` intrinsics (w, h, fx, fy, cx, cy)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def centred(cls, width: int, height: int, focal_px: float) -> PinholeCamera:
        """Square-pixel camera with the principal point at the image centre."""
        return cls(width, height, focal_px, focal_px, width / 2.0, height / 2.0)

    @property
    def params(self) -> list[float]:
        """Parameters in kapture ``PINHOLE`` order: [w, h, fx, fy, cx, cy]."""
        return [self.width, self.height, self.fx, self.fy, self.cx, self.cy]

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 calibration matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: int) -> PinholeCamera:
        """The same camera on a pixel grid ``factor`` times finer (for supersampling).

        With the pixel-centre convention, sub-pixel (i', j') of the fine grid is centred at
        ((j' + 0.5) / factor, (i' + 0.5) / factor) in coarse pixels, which is exactly what
        scaling fx, fy, cx, cy by ``factor`` gives.
        """
        return PinholeCamera(
            self.width * factor,
            self.height * factor,
            self.fx * factor,
            self.fy * factor,
            self.cx * factor,
            self.cy * factor,
        )

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Rays ``K^-1 [u, v, 1]`` (3, N) in the camera frame (z = 1) through pixels ``uv``."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        x = (uv[:, 0] - self.cx) / self.fx
        y = (uv[:, 1] - self.cy) / self.fy
        return np.stack([x, y, np.ones_like(x)])

    def pixel_rays(self) -> np.ndarray:
        """Rays through every pixel centre, shape (3, height, width), float32, z = 1 (read-only).

        Because z = 1, the ray parameter of a hit equals its z-depth in the camera frame.
        """
        return _pixel_rays(self)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N, 3) to pixel positions (N, 2)."""
        p = np.asarray(points_cam, dtype=np.float64)
        return np.stack(
            [self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1
        )


@cache
def _pixel_rays(camera: PinholeCamera) -> np.ndarray:
    # Cached: every view of a session shares the camera, and this grid is the same for all.
    jj, ii = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    rays = camera.rays(np.stack([jj.ravel(), ii.ravel()], axis=1))
    rays = rays.reshape(3, camera.height, camera.width).astype(np.float32)
    rays.flags.writeable = False
    return rays
