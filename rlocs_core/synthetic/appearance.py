"""Image appearance: day-query capture variation and night relighting of rendered views.

Night images are relit from the view's albedo and emission buffers rather than darkened day
images: bluish moonlight, sodium-orange street lamps whose light falls off with distance, and
lit windows / shop fronts / signs / lamp heads from the textures' emission masks. A camera-like
pipeline follows: a darker tone curve (gamma), optical blur, and signal-dependent sensor noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from rlocs_core.geometry import Pose
from rlocs_core.synthetic.camera import PinholeCamera
from rlocs_core.synthetic.colour import linear_to_srgb8
from rlocs_core.synthetic.render import RenderResult

_MOONLIGHT = np.array([0.02, 0.026, 0.045], np.float32)
_SODIUM = np.array([1.0, 0.6, 0.25], np.float32)
_LAMP_POWER = 1.3
_LAMP_CORE = 2.5  # metres: softens the 1 / d^2 fall-off near the lamp
_WINDOW_GLOW = np.array([1.0, 0.78, 0.5], np.float32) * 1.4
_NIGHT_GAMMA = 1.3
_NIGHT_BLUR_SIGMA = 0.7
_SHOT_NOISE = 0.004
_READ_NOISE = 0.004


def day_query_image(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A day query as another camera would take it: exposure and white-balance jitter, noise."""
    gain = rng.uniform(0.85, 1.15) * (1.0 + rng.normal(0.0, 0.03, 3))
    noisy = rgb.astype(np.float32) * gain.astype(np.float32) + rng.normal(
        0.0, 1.5, rgb.shape
    ).astype(np.float32)
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def lamp_irradiance(points: np.ndarray, lamps: np.ndarray) -> np.ndarray:
    """Sodium street-light irradiance (3, N) at world points (3, N) from lamp positions (L, 3).

    No shadows: all lamps stand in the open street that every camera looks into.
    """
    falloff = np.zeros(points.shape[1], np.float32)
    for lamp in lamps:
        d2 = ((points - lamp[:, None].astype(np.float32)) ** 2).sum(axis=0)
        falloff += _LAMP_CORE**2 / (_LAMP_CORE**2 + d2)
    return _SODIUM[:, None] * (_LAMP_POWER * falloff)[None]


def night_image(
    view: RenderResult,
    camera: PinholeCamera,
    pose: Pose,
    lamps: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Relight a rendered view as a night photograph (uint8 sRGB, same size)."""
    h, w = view.depth.shape
    light = np.broadcast_to(_MOONLIGHT, (h, w, 3)).copy()
    solid = np.isfinite(view.depth)
    # Rays have z = 1 in the camera frame, so depth scales them to the hit points.
    rays = pose.rotation.T.astype(np.float32) @ camera.pixel_rays()[:, solid]
    points = pose.center.astype(np.float32)[:, None] + rays * view.depth[solid]
    light[solid] += lamp_irradiance(points, lamps).T
    # Light from inside shows through the pane content: curtains glow in their own colour.
    glow = view.emission[..., None] * _WINDOW_GLOW * (0.4 + view.albedo)
    radiance = view.albedo * light + glow
    radiance = np.clip(radiance, 0.0, 1.0) ** _NIGHT_GAMMA
    radiance = cv2.GaussianBlur(radiance, (0, 0), _NIGHT_BLUR_SIGMA)
    sigma = np.sqrt(_SHOT_NOISE * radiance + _READ_NOISE**2)
    radiance = radiance + sigma * rng.standard_normal(radiance.shape).astype(np.float32)
    return linear_to_srgb8(radiance)
