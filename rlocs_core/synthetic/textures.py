"""Textures (the mip-mapped container), the sky, and the textures of everything but facades.

Every texture is generated from a ``numpy.random.Generator`` and covers one planar quad: its
width spans the quad's u edge and its height the v edge, at a fixed texel density (texels per
metre) chosen per material so that the detail is a few pixels wide at 5-20 m. Patterns are
authored in sRGB and stored in linear RGB, mip-mapped so that distant surfaces are pre-filtered
(aliasing would make keypoints unrepeatable between views). A fourth channel holds emission
(lit windows, shop fronts, signs, lamps) used only by the night relighting.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rlocs_core.synthetic import patterns as pt
from rlocs_core.synthetic.colour import srgb_to_linear

#: Texel densities (texels per metre) per kind of surface (facades: see ``facades``).
GROUND_DENSITY = 64.0
YARD_DENSITY = 40.0
DETAIL_DENSITY = 64.0

# cv2.remap (used for texture sampling) only addresses images smaller than SHRT_MAX.
_MAX_SIDE = 32766
_MIN_LEVEL_SIDE = 4

_GREENS = ((0.2, 0.36, 0.13), (0.27, 0.42, 0.16), (0.16, 0.3, 0.14), (0.33, 0.4, 0.14))


@dataclass(frozen=True, eq=False)
class Texture:
    """A mip-mapped texture covering one quad.

    ``levels[k]`` is an (h_k, w_k, 4) float32 array: linear RGB albedo and emission, level 0
    at full resolution and each further level half the size. ``alpha`` is an optional
    full-resolution boolean cut-out (True = solid) for leaves and fences.
    """

    levels: tuple[np.ndarray, ...]
    alpha: np.ndarray | None = None

    @classmethod
    def from_srgb(
        cls, srgb: np.ndarray, emission: np.ndarray | None = None, alpha: np.ndarray | None = None
    ) -> Texture:
        """Build the mip pyramid from an sRGB image in [0, 1] and optional emission / alpha."""
        h, w = srgb.shape[:2]
        if max(h, w) > _MAX_SIDE:
            raise ValueError(f"texture {w}x{h} exceeds {_MAX_SIDE} texels per side")
        glow = np.zeros((h, w), np.float32) if emission is None else emission.astype(np.float32)
        levels = [np.dstack([srgb_to_linear(srgb), glow])]
        while min(levels[-1].shape[:2]) >= 2 * _MIN_LEVEL_SIDE:
            levels.append(cv2.pyrDown(levels[-1]))
        return cls(tuple(levels), alpha)

    @property
    def width(self) -> int:
        """Width of level 0 in texels."""
        return self.levels[0].shape[1]


@dataclass(frozen=True, eq=False)
class Sky:
    """Analytic sky: a zenith-to-horizon gradient with soft clouds on a plane 1 km up.

    Being a function of direction only, it is seamless and consistent across views (it sits
    at infinity). Clouds are low-frequency, so they add few keypoints.
    """

    zenith: np.ndarray
    horizon: np.ndarray
    waves: np.ndarray
    phases: np.ndarray

    def radiance(self, directions: np.ndarray) -> np.ndarray:
        """Linear RGB radiance (N, 3) for world directions (3, N) in a z-up frame."""
        d = directions / np.linalg.norm(directions, axis=0)
        up = np.clip(d[2], 0.0, 1.0)
        mix = (1.0 - up) ** 3
        colour = self.zenith[None] * (1.0 - mix[:, None]) + self.horizon[None] * mix[:, None]
        # Project onto the cloud layer; far-away (near-horizon) clouds fade out.
        plane = d[:2] * (1000.0 / np.maximum(d[2], 0.05))
        field = np.sin(self.waves @ plane + self.phases[:, None]).mean(axis=0)
        cloud = np.clip(2.5 * field - 0.1, 0.0, 1.0) * np.clip(4.0 * up, 0.0, 1.0) * 0.45
        white = np.array([0.9, 0.91, 0.93])
        return (colour * (1.0 - cloud[:, None]) + white[None] * cloud[:, None]).astype(np.float32)


def sky_model(rng: np.random.Generator) -> Sky:
    """A random day sky."""
    angles = rng.uniform(0.0, 2.0 * np.pi, 6)
    wavelengths = rng.uniform(300.0, 1200.0, 6)
    waves = (
        np.stack([np.cos(angles), np.sin(angles)], axis=1) * (2.0 * np.pi / wavelengths)[:, None]
    )
    zenith = srgb_to_linear(np.array([0.3, 0.5, 0.82]) + rng.uniform(-0.04, 0.04, 3))
    horizon = srgb_to_linear(np.array([0.78, 0.85, 0.92]) + rng.uniform(-0.03, 0.03, 3))
    return Sky(zenith, horizon, waves, rng.uniform(0.0, 2.0 * np.pi, 6))


def wall_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """A free-standing wall (yard, low walls): masonry or plaster, graffiti and posters."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    material = str(rng.choice(list(pt.MATERIALS)))
    img = pt.MATERIALS[material](
        rng, shape, m, pt.pick(rng, pt.MATERIAL_COLOURS[material], 0.06)
    ).astype(np.float32)
    img[: max(round(0.1 * m), 1)] = pt.pick(rng, pt.TRIM)  # coping stones
    pt.scribbles(rng, img, (0.2 * m, shape[0] - 0.2 * m, 0, shape[1]), int(rng.integers(1, 6)), m)
    pt.posters(rng, img, int(rng.integers(0, 3)), shape[0] + 0.8 * m, m)
    return Texture.from_srgb(img)


# --------------------------------------------------------------------------- ground and props


def road_texture(rng: np.random.Generator, length_m: float, width_m: float) -> Texture:
    """Asphalt along u with lane markings, a zebra crossing, repairs, cracks and manholes."""
    m = GROUND_DENSITY
    h, w = pt.texel_shape(length_m, width_m, m)
    grey = rng.uniform(0.28, 0.36)
    tone = grey * (1.0 + 0.1 * pt.value_noise(rng, (h, w), 3.0 * m, 7)) + pt.grain(
        rng, (h, w), 0.045
    )
    tone += (rng.random((h, w), dtype=np.float32) < 0.01) * 0.18  # exposed aggregate
    img = np.repeat(tone[..., None], 3, axis=2) * np.array([1.0, 1.0, 1.03])
    for _ in range(int(length_m / 6)):  # repair patches with a sealed edge
        y0, x0 = rng.uniform(0, h), rng.uniform(0, w)
        ph, pw = rng.uniform(0.5, 2.5) * m, rng.uniform(0.5, 3.5) * m
        region = pt.region(img, y0, y0 + ph, x0, x0 + pw)
        img[region] *= rng.uniform(0.7, 1.2)
        cv2.rectangle(
            img, (round(x0), round(y0)), (round(x0 + pw), round(y0 + ph)), (0.12, 0.12, 0.13), 2
        )
    for _ in range(int(length_m / 3)):  # oil stains
        centre = (round(rng.uniform(0, w)), round(rng.uniform(0, h)))
        axes = (round(rng.uniform(0.1, 0.5) * m), round(rng.uniform(0.1, 0.3) * m))
        cv2.ellipse(
            img, centre, axes, rng.uniform(0, 180), 0, 360, (0.16, 0.16, 0.17), -1, cv2.LINE_AA
        )
    pt.cracks(rng, img, int(length_m), m, (0.1, 0.1, 0.1))
    wear = (0.75 + 0.25 * pt.value_noise(rng, (h, w), 0.4 * m, 3))[..., None]
    paint = np.array([0.88, 0.88, 0.84])
    # Markings: edge lines, a dashed centre line and a zebra crossing.
    line = 0.12 * m
    for y in (0.35 * m, h - 0.35 * m - line):
        region = pt.region(img, y, y + line, 0, w)
        img[region] = paint * wear[region]
    dash, gap = 3.0 * m, 3.0 * m
    for x in np.arange(rng.uniform(0, gap), w, dash + gap):
        region = pt.region(img, h / 2 - line / 2, h / 2 + line / 2, x, x + dash)
        img[region] = paint * wear[region]
    zebra = rng.uniform(0.3, 0.7) * w
    for k in range(int(rng.integers(5, 9))):
        region = pt.region(img, 0.8 * m, h - 0.8 * m, zebra + k * m, zebra + (k + 0.5) * m)
        img[region] = paint * wear[region]
    for _ in range(int(rng.integers(2, 5))):  # manhole covers with a cast grid
        centre = (round(rng.uniform(0, w)), round(rng.uniform(0.2, 0.8) * h))
        radius = round(0.32 * m)
        cv2.circle(img, centre, radius, (0.2, 0.2, 0.21), -1, cv2.LINE_AA)
        (cx, cy), casting = centre, (0.35, 0.34, 0.33)
        for k in range(-3, 4):
            o = round(k * radius / 3.5)
            cv2.line(img, (cx + o, cy - radius), (cx + o, cy + radius), casting, 1, cv2.LINE_AA)
            cv2.line(img, (cx - radius, cy + o), (cx + radius, cy + o), casting, 1, cv2.LINE_AA)
        cv2.circle(img, centre, radius, (0.12, 0.12, 0.12), 2, cv2.LINE_AA)
    return Texture.from_srgb(np.clip(img, 0.0, 1.0))


def sidewalk_texture(rng: np.random.Generator, length_m: float, width_m: float) -> Texture:
    """Paving tiles with per-tile colour, dark joints, stains, chewing-gum dots and drain grates."""
    m = GROUND_DENSITY
    shape = pt.texel_shape(length_m, width_m, m)
    tile = rng.uniform(0.3, 0.5) * m
    tiles = pt.tile_grid(
        shape, tile, tile * rng.choice([1.0, 2.0]), rng.choice([0.0, 0.5]), 0.015 * m
    )
    colour = pt.pick(rng, ((0.66, 0.64, 0.6), (0.62, 0.55, 0.5), (0.55, 0.56, 0.58)), 0.04)
    tone = (
        1.0
        + pt.per_tile(rng, tiles, 0.07, 1)
        + 0.06 * pt.value_noise(rng, shape, 1.5 * m, 5)[..., None]
    )
    img = np.where(tiles.joint[..., None], colour * 0.45, colour * tone)
    img += pt.grain(rng, shape, 0.03)[..., None]
    for _ in range(int(length_m * width_m / 2)):
        centre = (round(rng.uniform(0, shape[1])), round(rng.uniform(0, shape[0])))
        cv2.circle(
            img,
            centre,
            max(1, round(rng.uniform(0.01, 0.03) * m)),
            (0.3, 0.3, 0.3),
            -1,
            cv2.LINE_AA,
        )
    for _ in range(int(length_m / 4)):
        centre = (round(rng.uniform(0, shape[1])), round(rng.uniform(0, shape[0])))
        axes = (round(rng.uniform(0.2, 0.6) * m), round(rng.uniform(0.1, 0.4) * m))
        cv2.ellipse(
            img, centre, axes, rng.uniform(0, 180), 0, 360, tuple(colour * 0.75), -1, cv2.LINE_AA
        )
    for _ in range(int(length_m / 12) + 1):
        y0, x0 = rng.uniform(0, shape[0] - 0.5 * m), rng.uniform(0, shape[1] - 0.5 * m)
        grate = pt.region(img, y0, y0 + 0.5 * m, x0, x0 + 0.5 * m)
        cols = np.arange(grate[1].stop - grate[1].start)[None, :, None]
        img[grate] = np.where(cols % max(round(0.05 * m), 2) == 0, 0.45, 0.15)
    return Texture.from_srgb(np.clip(img, 0.0, 1.0))


def concrete_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """Weathered grey concrete (kerbs)."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    img = pt.MATERIALS["plaster"](rng, shape, m, pt.pick(rng, ((0.62, 0.62, 0.6),), 0.04))
    # One row of 1 m "tiles": expansion joints every metre.
    tiles = pt.tile_grid(shape, shape[0] + 1, 1.0 * m, 0.0, 0.02 * m)
    return Texture.from_srgb(np.clip(np.where(tiles.joint[..., None], img * 0.6, img), 0.0, 1.0))


def grass_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """Lawn with mottled tone, bare patches and flowers."""
    m = YARD_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    green = pt.pick(rng, _GREENS, 0.03)
    tone = 1.0 + 0.18 * pt.value_noise(rng, shape, 1.0 * m, 5) + pt.grain(rng, shape, 0.08)
    img = green * tone[..., None]
    bare = pt.value_noise(rng, shape, 2.0 * m, 3) > 0.35
    img = np.where(bare[..., None], np.array([0.42, 0.35, 0.25]) * tone[..., None], img)
    dots = rng.random(shape, dtype=np.float32) < 0.004
    img[dots] = pt.pick(rng, ((0.95, 0.95, 0.9), (0.95, 0.85, 0.2), (0.8, 0.3, 0.6)), 0.05)
    return Texture.from_srgb(np.clip(img, 0.0, 1.0))


def _foliage_image(rng: np.random.Generator, shape: tuple[int, int], density: float) -> np.ndarray:
    green = pt.pick(rng, _GREENS, 0.04)
    clusters = pt.value_noise(rng, shape, 0.07 * density, 2)  # leaf clusters of a few centimetres
    masses = pt.value_noise(rng, shape, 0.6 * density, 3)  # light and shadow across the crown
    shade = np.clip(0.62 + 0.3 * masses + 0.55 * clusters, 0.15, 1.4)
    yellow = np.clip(pt.value_noise(rng, shape, 1.0 * density, 2), 0.0, 1.0)[..., None] * 0.25
    img = (green * (1.0 - yellow) + np.array([0.55, 0.55, 0.15]) * yellow) * shade[..., None]
    highlights = rng.random(shape, dtype=np.float32) < 0.015
    img[highlights] *= 1.6
    return np.clip(img, 0.0, 1.0)


def foliage_texture(
    rng: np.random.Generator, width_m: float, height_m: float, crown: bool
) -> Texture:
    """Leaves; with ``crown`` a ragged tree-crown silhouette with gaps becomes the alpha cut-out."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    img = _foliage_image(rng, shape, m)
    if not crown:
        return Texture.from_srgb(img)
    yy = np.linspace(-1.0, 1.0, shape[0])[:, None]
    xx = np.linspace(-1.0, 1.0, shape[1])[None, :]
    edge = 0.82 + 0.16 * pt.value_noise(rng, shape, 0.5 * m, 3)
    holes = pt.value_noise(rng, shape, 0.2 * m, 2) > 0.5
    return Texture.from_srgb(img, alpha=(np.hypot(xx, yy) < edge) & ~holes)


def bark_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """Tree bark: vertical furrows."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    furrows = pt.value_noise(rng, shape, (0.4 * m, 0.03 * m), 3)
    img = (
        pt.pick(rng, ((0.36, 0.28, 0.21), (0.42, 0.38, 0.33)), 0.03)
        * (0.8 + 0.35 * furrows)[..., None]
    )
    return Texture.from_srgb(np.clip(img, 0.0, 1.0))


def metal_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """Painted metal (poles, lamp arms) with bands of stickers and rust spots."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    paint = pt.pick(rng, ((0.2, 0.24, 0.22), (0.3, 0.3, 0.32), (0.12, 0.12, 0.13)), 0.03)
    img = paint * (1.0 + 0.08 * pt.value_noise(rng, shape, 0.3 * m, 3))[..., None]
    for _ in range(int(rng.integers(1, 4))):
        y0 = rng.uniform(0, shape[0])
        img[pt.region(img, y0, y0 + rng.uniform(0.05, 0.15) * m, 0, shape[1])] = pt.pick(
            rng, pt.PAINT, 0.05
        )
    rust = pt.value_noise(rng, shape, 0.1 * m, 2) > 0.55
    img[rust] = np.array([0.45, 0.25, 0.12])
    return Texture.from_srgb(np.clip(img, 0.0, 1.0))


def lamp_glass_texture() -> Texture:
    """The diffuser under a street-lamp head: pale, and fully emissive at night."""
    return Texture.from_srgb(np.full((8, 8, 3), 0.9, np.float32), np.ones((8, 8), np.float32))


def fence_texture(rng: np.random.Generator, width_m: float, height_m: float) -> Texture:
    """Metal railings: vertical bars and two rails as an alpha cut-out."""
    m = DETAIL_DENSITY
    shape = pt.texel_shape(width_m, height_m, m)
    pitch = rng.uniform(0.1, 0.16) * m
    cols = np.arange(shape[1])[None, :]
    rows = np.arange(shape[0])[:, None]
    bars = (cols % pitch) < max(0.03 * m, 1.5)
    rails = (rows < 0.06 * m) | (np.abs(rows - 0.85 * shape[0]) < 0.03 * m)
    colour = pt.pick(rng, ((0.1, 0.12, 0.1), (0.35, 0.35, 0.38), (0.15, 0.25, 0.18)), 0.03)
    img = colour * (1.0 + 0.15 * pt.value_noise(rng, shape, 0.2 * m, 3))[..., None]
    return Texture.from_srgb(np.clip(img, 0.0, 1.0), alpha=bars | rails)
