"""Vectorised ray casting of a :class:`~rlocs_core.synthetic.scene.Scene`.

For each pixel the nearest quad hit along its ray wins (correct occlusion regardless of the
order of the quads). To keep this fast in numpy, each quad is only tested against the rays
inside the screen-space bounding box of its (near-plane clipped) projection, and quads seen
from behind are skipped. Rays are ``K^-1 [u, v, 1]`` (z = 1 in the camera frame), so the ray
parameter of a hit is directly its z-depth.

Colour is supersampled (``supersample`` x ``supersample`` rays per pixel, box-filtered) and
textures are sampled trilinearly from their mip pyramids, so that keypoints are repeatable.
Depth and labels are those of the exact pixel-centre ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rlocs_core.geometry import Pose
from rlocs_core.synthetic.camera import PinholeCamera
from rlocs_core.synthetic.colour import linear_to_srgb8
from rlocs_core.synthetic.scene import Quad, Scene, TrainId

#: Hits closer than this (metres, z-depth) are ignored; also the near clipping plane.
NEAR = 0.05
_DAY_AMBIENT = 0.62
_DAY_SUN = 0.6
_DAY_EXPOSURE = 1.15
# Points are laid out in rows of this many for cv2.remap, which limits image sides to SHRT_MAX.
_REMAP_ROW = 1024


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered view.

    ``rgb``: (H, W, 3) uint8 sRGB in day light. ``depth``: (H, W) float32 z-depth in metres
    (``inf`` for sky). ``labels``: (H, W) uint8 Cityscapes train ids. ``albedo``: (H, W, 3)
    float32 linear unlit reflectance (sky: its radiance) and ``emission``: (H, W) float32 glow
    in [0, 1]; these two let :mod:`~rlocs_core.synthetic.appearance` relight the view.
    """

    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    albedo: np.ndarray
    emission: np.ndarray


@dataclass(frozen=True, eq=False)
class _Hits:
    depth: np.ndarray  # (H, W) float32, inf where nothing was hit
    index: np.ndarray  # (H, W) int32 quad index, -1 for sky
    boxes: dict[int, tuple[slice, slice]]  # screen boxes of the quads that were tested


def _plane_coords(
    quad: Quad, origin: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ray parameter t, quad coordinates (u, v) and ``d . normal`` for rays ``origin + t d``."""
    n = quad.normal
    eu = quad.edge_u / float(quad.edge_u @ quad.edge_u)
    ev = quad.edge_v / float(quad.edge_v @ quad.edge_v)
    rel = origin - quad.origin
    # Python floats keep the float32 arrays float32 (numpy scalars would promote to float64).
    nx, ny, nz = (float(c) for c in n)
    ux, uy, uz = (float(c) for c in eu)
    vx, vy, vz = (float(c) for c in ev)
    denom = dx * nx + dy * ny + dz * nz
    with np.errstate(divide="ignore", invalid="ignore"):
        t = float(-(rel @ n)) / denom
        u = float(rel @ eu) + t * (dx * ux + dy * uy + dz * uz)
        v = float(rel @ ev) + t * (dx * vx + dy * vy + dz * vz)
    return t, u, v, denom


def _in_front(quad: Quad, origin: np.ndarray) -> bool:
    """Whether ``origin`` is on the front side of the quad's plane."""
    return float((origin - quad.origin) @ quad.normal) > 0.0


def _faces_camera(quad: Quad, origin: np.ndarray) -> bool:
    return quad.two_sided or _in_front(quad, origin)


def _intersect(
    quad: Quad, q: int, origin: np.ndarray, dirs: np.ndarray, depth: np.ndarray, index: np.ndarray
) -> None:
    """Update ``depth`` / ``index`` (views, any shape) in place where quad ``q`` is nearer."""
    t, u, v, _ = _plane_coords(quad, origin, dirs[0], dirs[1], dirs[2])
    with np.errstate(invalid="ignore"):
        hit = (t > NEAR) & (t < depth) & (u >= 0.0) & (u < 1.0) & (v >= 0.0) & (v < 1.0)
    alpha = quad.texture.alpha
    if alpha is not None and hit.any():
        h, w = alpha.shape
        cols = np.minimum((u[hit] * w).astype(np.int32), w - 1)
        rows = np.minimum((v[hit] * h).astype(np.int32), h - 1)
        hit[hit] = alpha[rows, cols]
    depth[hit] = t[hit]
    index[hit] = q


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """Clip a camera-frame polygon (N, 3) to z >= NEAR (Sutherland-Hodgman, one plane)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if a[2] >= NEAR:
            out.append(a)
        if (a[2] >= NEAR) != (b[2] >= NEAR):
            out.append(a + (NEAR - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out).reshape(-1, 3)


def _screen_box(quad: Quad, camera: PinholeCamera, pose: Pose) -> tuple[slice, slice] | None:
    """Rows / columns whose pixel-centre rays can hit ``quad`` (with a one-pixel margin)."""
    poly = _clip_near(pose.transform(quad.corners))
    if len(poly) < 3:
        return None
    uv = camera.project(poly)
    # Pixel j is centred at j + 0.5, hence the -0.5 shifts.
    c0 = max(int(np.floor(uv[:, 0].min() - 0.5)), 0)
    c1 = min(int(np.floor(uv[:, 0].max() - 0.5)) + 2, camera.width)
    r0 = max(int(np.floor(uv[:, 1].min() - 0.5)), 0)
    r1 = min(int(np.floor(uv[:, 1].max() - 0.5)) + 2, camera.height)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def _world_rays(camera: PinholeCamera, pose: Pose) -> np.ndarray:
    rays = camera.pixel_rays()
    world = pose.rotation.T.astype(np.float32) @ rays.reshape(3, -1)
    return world.reshape(rays.shape)


def _cast_grid(scene: Scene, camera: PinholeCamera, pose: Pose, dirs: np.ndarray) -> _Hits:
    h, w = dirs.shape[1:]
    depth = np.full((h, w), np.inf, np.float32)
    index = np.full((h, w), -1, np.int32)
    boxes: dict[int, tuple[slice, slice]] = {}
    origin = pose.center
    for q, quad in enumerate(scene.quads):
        if not _faces_camera(quad, origin):
            continue
        box = _screen_box(quad, camera, pose)
        if box is None:
            continue
        _intersect(quad, q, origin, dirs[:, box[0], box[1]], depth[box], index[box])
        boxes[q] = box
    return _Hits(depth, index, boxes)


def cast_rays(
    scene: Scene, camera: PinholeCamera, pose: Pose, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays through arbitrary pixel positions ``uv`` (N, 2).

    Returns the z-depth of the nearest hit (N,) (``inf`` for sky) and the index of the quad
    hit in ``scene.quads`` (N,) (-1 for sky).
    """
    dirs = (pose.rotation.T @ camera.rays(uv)).astype(np.float32)
    depth = np.full(dirs.shape[1], np.inf, np.float32)
    index = np.full(dirs.shape[1], -1, np.int32)
    origin = pose.center
    for q, quad in enumerate(scene.quads):
        if _faces_camera(quad, origin):
            _intersect(quad, q, origin, dirs, depth, index)
    return depth, index


def _bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinearly sample ``image`` (h, w, C) at texture coordinates in [0, 1] -> (N, C)."""
    n = u.size
    h, w = image.shape[:2]
    rows = -(-n // _REMAP_ROW)
    map_x = np.zeros(rows * _REMAP_ROW, np.float32)
    map_y = np.zeros(rows * _REMAP_ROW, np.float32)
    map_x[:n] = u * w - 0.5  # texel (0, 0) is centred at (0.5 / w, 0.5 / h)
    map_y[:n] = v * h - 0.5
    out = cv2.remap(
        image,
        map_x.reshape(rows, -1),
        map_y.reshape(rows, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.reshape(rows * _REMAP_ROW, -1)[:n]


def _sample(
    levels: tuple[np.ndarray, ...], u: np.ndarray, v: np.ndarray, level: np.ndarray
) -> np.ndarray:
    """Trilinear sample: bilinear in the two mip levels around ``level``, blended."""
    level = np.clip(level, 0.0, len(levels) - 1.0)
    base = np.floor(level).astype(np.int32)
    frac = (level - base).astype(np.float32)
    out = np.empty((u.size, levels[0].shape[2]), np.float32)
    for k in np.unique(base):
        sel = base == k
        value = _bilinear(levels[k], u[sel], v[sel])
        if k + 1 < len(levels):
            value += (_bilinear(levels[k + 1], u[sel], v[sel]) - value) * frac[sel, None]
        out[sel] = value
    return out


def _day_shade(quad: Quad, origin: np.ndarray, sun: np.ndarray) -> float:
    normal = quad.normal if _in_front(quad, origin) else -quad.normal  # two-sided from behind
    return _DAY_AMBIENT + _DAY_SUN * max(0.0, float(normal @ sun))


def _shade(
    scene: Scene, camera: PinholeCamera, pose: Pose, dirs: np.ndarray, hits: _Hits
) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray texture samples (H, W, 4: linear albedo + emission) and day shading (H, W)."""
    h, w = hits.depth.shape
    texels = np.zeros((h, w, 4), np.float32)
    shade = np.ones((h, w), np.float32)
    origin = pose.center
    focal = float(np.sqrt(camera.fx * camera.fy))
    for q, (rs, cs) in hits.boxes.items():
        rows, cols = np.nonzero(hits.index[rs, cs] == q)
        if rows.size == 0:
            continue
        rows += rs.start
        cols += cs.start
        quad = scene.quads[q]
        d = dirs[:, rows, cols]
        t, u, v, denom = _plane_coords(quad, origin, d[0], d[1], d[2])
        cos = np.abs(denom) / np.linalg.norm(d, axis=0)
        # Texel footprint of one ray: depth / focal metres across, stretched by obliquity
        # (geometric mean of the two axes of the elliptical footprint).
        footprint = t / focal * quad.texel_density / np.sqrt(np.maximum(cos, 0.02))
        level = np.log2(np.maximum(footprint, 1e-6))
        texels[rows, cols] = _sample(
            quad.texture.levels, np.clip(u, 0.0, 1.0), np.clip(v, 0.0, 1.0), level
        )
        shade[rows, cols] = _day_shade(quad, origin, scene.sun_direction)
    sky = hits.index < 0
    if sky.any():
        texels[sky, :3] = scene.sky.radiance(dirs[:, sky])
    return texels, shade


def _box_filter(image: np.ndarray, factor: int) -> np.ndarray:
    """Average ``factor`` x ``factor`` blocks (INTER_AREA is exactly that for integer factors)."""
    if factor == 1:
        return image
    h, w = image.shape[0] // factor, image.shape[1] // factor
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def render(scene: Scene, camera: PinholeCamera, pose: Pose, supersample: int = 2) -> RenderResult:
    """Render ``scene`` seen by ``camera`` at ``pose`` (cam_from_world)."""
    fine = camera.scaled(supersample)
    dirs = _world_rays(fine, pose)
    hits = _cast_grid(scene, fine, pose, dirs)
    texels, shade = _shade(scene, fine, pose, dirs, hits)
    if supersample % 2 == 1:  # the middle sub-pixel ray is the pixel-centre ray
        k = supersample // 2
        depth, index = (
            hits.depth[k::supersample, k::supersample],
            hits.index[k::supersample, k::supersample],
        )
    else:
        centre = _cast_grid(scene, camera, pose, _world_rays(camera, pose))
        depth, index = centre.depth, centre.index
    # Index -1 (sky) picks the last entry.
    lut = np.array([int(quad.label) for quad in scene.quads] + [int(TrainId.SKY)], np.uint8)
    radiance = texels[..., :3] * shade[..., None] * _DAY_EXPOSURE
    return RenderResult(
        rgb=linear_to_srgb8(_box_filter(radiance, supersample)),
        depth=np.ascontiguousarray(depth),
        labels=lut[index],
        albedo=_box_filter(texels[..., :3], supersample),
        emission=_box_filter(texels[..., 3], supersample),
    )
