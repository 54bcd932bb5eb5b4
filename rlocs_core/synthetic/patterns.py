"""Drawing primitives, noise, tilings and wall materials shared by the texture generators.

All functions draw in sRGB floats in [0, 1] with sizes in texels; ``density`` arguments give
texels per metre so that physical sizes (a brick, a sign) stay right at any resolution.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

RGB = tuple[float, float, float]

_ALPHABET = np.array(list("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789&"))
_FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_SCRIPT_SIMPLEX,
)

_BRICK = (
    (0.56, 0.27, 0.19),
    (0.63, 0.37, 0.26),
    (0.46, 0.29, 0.23),
    (0.74, 0.6, 0.43),
    (0.52, 0.46, 0.43),
)
_STONE = ((0.73, 0.69, 0.61), (0.61, 0.59, 0.56), (0.79, 0.73, 0.6), (0.56, 0.51, 0.46))
_PLASTER = (
    (0.86, 0.78, 0.62),
    (0.76, 0.55, 0.45),
    (0.62, 0.71, 0.73),
    (0.88, 0.86, 0.8),
    (0.81, 0.68, 0.5),
    (0.6, 0.66, 0.55),
    (0.9, 0.74, 0.7),
    (0.7, 0.62, 0.78),
)
FRAMES = (
    (0.93, 0.93, 0.9),
    (0.36, 0.22, 0.15),
    (0.16, 0.31, 0.21),
    (0.25, 0.25, 0.28),
    (0.58, 0.12, 0.1),
)
TRIM = ((0.86, 0.84, 0.79), (0.71, 0.69, 0.63), (0.56, 0.53, 0.5), (0.92, 0.9, 0.84))
FABRICS = (
    (0.85, 0.82, 0.72),
    (0.72, 0.2, 0.18),
    (0.25, 0.35, 0.6),
    (0.9, 0.75, 0.3),
    (0.4, 0.6, 0.35),
    (0.95, 0.95, 0.95),
    (0.55, 0.3, 0.5),
    (0.3, 0.25, 0.2),
)
PAINT = (
    (0.95, 0.2, 0.15),
    (0.1, 0.55, 0.95),
    (0.98, 0.85, 0.1),
    (0.2, 0.8, 0.3),
    (0.9, 0.3, 0.8),
    (0.05, 0.05, 0.05),
    (0.98, 0.98, 0.98),
    (1.0, 0.5, 0.0),
)


def value_noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    cell: float | tuple[float, float],
    octaves: int = 4,
    gain: float = 0.5,
) -> np.ndarray:
    """Multi-octave value noise, roughly in [-1, 1], float32 of ``shape``.

    ``cell`` is the lattice spacing of the coarsest octave in texels (a (rows, cols) pair gives
    anisotropic noise, e.g. vertical streaks); each octave halves it, down to one texel.
    """
    h, w = shape
    cy, cx = (cell, cell) if isinstance(cell, (int, float)) else cell
    cy, cx = max(cy, 1.0), max(cx, 1.0)
    total = np.zeros((h, w), np.float32)
    amplitude, weight = 1.0, 0.0
    for _ in range(octaves):
        gh, gw = int(np.ceil(h / cy)) + 2, int(np.ceil(w / cx)) + 2
        lattice = rng.uniform(-1.0, 1.0, (gh, gw)).astype(np.float32)
        size = (max(round(gw * cx), w), max(round(gh * cy), h))
        total += amplitude * cv2.resize(lattice, size, interpolation=cv2.INTER_CUBIC)[:h, :w]
        weight += amplitude
        amplitude *= gain
        if min(cy, cx) < 2.0:
            break
        cy, cx = cy / 2.0, cx / 2.0
    return total / weight


def grain(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Fine texel-scale grain (slightly blurred white noise) with standard deviation ~``sigma``."""
    g = cv2.GaussianBlur(rng.standard_normal(shape, dtype=np.float32), (0, 0), 0.7)
    return g * (sigma / 0.45)


def jitter(rng: np.random.Generator, colour: RGB, amount: float = 0.05) -> np.ndarray:
    """``colour`` with each channel moved by up to ``amount``."""
    return np.clip(np.asarray(colour) + rng.uniform(-amount, amount, 3), 0.0, 1.0)


def pick(rng: np.random.Generator, palette: tuple[RGB, ...], amount: float = 0.05) -> np.ndarray:
    """A random colour of ``palette``, jittered so that no two surfaces share it exactly."""
    return jitter(rng, palette[rng.integers(len(palette))], amount)


def texel_shape(width_m: float, height_m: float, density: float) -> tuple[int, int]:
    """(rows, cols) of a texture covering ``width_m`` x ``height_m`` (at least 4 x 4 texels)."""
    return max(round(height_m * density), 4), max(round(width_m * density), 4)


def region(img: np.ndarray, y0: float, y1: float, x0: float, x1: float) -> tuple[slice, slice]:
    """Slices for a rectangle clipped to the image (so negative starts never wrap around)."""
    h, w = img.shape[:2]
    return (
        slice(min(max(round(y0), 0), h), min(max(round(y1), 0), h)),
        slice(min(max(round(x0), 0), w), min(max(round(x1), 0), w)),
    )


class Tiles(NamedTuple):
    """Per-texel tile row / column, position (fy, fx) in [0, 1) inside the tile, joint mask."""

    row: np.ndarray
    col: np.ndarray
    fy: np.ndarray
    fx: np.ndarray
    joint: np.ndarray


def tile_grid(
    shape: tuple[int, int], tile_h: float, tile_w: float, stagger: float, joint: float
) -> Tiles:
    """Rectangular tiling (bricks, blocks, pavers) with every other row shifted by ``stagger``.

    Returns per-texel tile indices, position inside the tile in [0, 1) and the joint mask.
    """
    h, w = shape
    y = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / tile_h
    row = np.floor(y).astype(np.int32)
    x = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / tile_w + stagger * (row % 2)
    col = np.floor(x).astype(np.int32)
    fy, fx = np.broadcast_to(y - row, (h, w)), x - col
    is_joint = (fy < joint / tile_h) | (fx < joint / tile_w)
    return Tiles(np.broadcast_to(row, (h, w)), col, fy, fx, is_joint)


def per_tile(rng: np.random.Generator, tiles: Tiles, sigma: float, channels: int = 3) -> np.ndarray:
    """Independent N(0, sigma) values per tile, broadcast to texels: (h, w, channels)."""
    table = rng.normal(0.0, sigma, (tiles.row.max() + 1, tiles.col.max() + 1, channels))
    return table[tiles.row, tiles.col].astype(np.float32)


def text_patch(
    rng: np.random.Generator, h: int, w: int, bg: np.ndarray, fg: np.ndarray
) -> np.ndarray:
    """A sign: random letters centred on a plain background with a border, sRGB float (h, w, 3)."""
    canvas = np.empty((h, w, 3), np.uint8)
    canvas[:] = np.round(bg * 255).astype(np.uint8)
    text = "".join(rng.choice(_ALPHABET, size=int(rng.integers(3, 9))))
    font = _FONTS[rng.integers(len(_FONTS))]
    thickness = max(1, h // 9)
    (tw, th), base = cv2.getTextSize(text, font, 1.0, thickness)
    scale = min(0.88 * w / tw, 0.7 * h / (th + base))
    (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
    colour = tuple(int(c) for c in np.round(fg * 255))
    cv2.putText(
        canvas, text, ((w - tw) // 2, (h + th) // 2), font, scale, colour, thickness, cv2.LINE_AA
    )
    cv2.rectangle(canvas, (0, 0), (w - 1, h - 1), colour, max(1, h // 16))
    return canvas.astype(np.float32) / 255.0


def contrasting(rng: np.random.Generator, colour: np.ndarray) -> np.ndarray:
    """A random paint colour far enough from ``colour`` to be legible on it."""
    for _ in range(8):
        candidate = pick(rng, PAINT, 0.03)
        if np.abs(candidate - colour).sum() > 0.9:
            return candidate
    return np.ones(3) - np.round(colour)


def _random_walk(
    rng: np.random.Generator, start: np.ndarray, steps: int, step: float
) -> np.ndarray:
    return np.round(start + np.cumsum(rng.normal(0.0, step, (steps, 2)), axis=0)).astype(np.int32)


def scribbles(
    rng: np.random.Generator,
    img: np.ndarray,
    box: tuple[float, float, float, float],
    count: int,
    density: float,
) -> None:
    """Graffiti: bright random-walk strokes and bubble outlines inside ``box`` (y0, y1, x0, x1)."""
    y0, y1, x0, x1 = box
    if y1 - y0 < 4 or x1 - x0 < 4:
        return
    for _ in range(count):
        colour = tuple(float(c) for c in pick(rng, PAINT, 0.05))
        centre = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        thickness = max(1, round(rng.uniform(0.03, 0.08) * density))
        pts = _random_walk(rng, centre, int(rng.integers(5, 12)), 0.25 * density)
        cv2.polylines(img, [pts], False, colour, thickness, cv2.LINE_AA)
        axes = (
            max(2, round(rng.uniform(0.1, 0.4) * density)),
            max(2, round(rng.uniform(0.1, 0.3) * density)),
        )
        cv2.ellipse(
            img,
            (round(centre[0]), round(centre[1])),
            axes,
            rng.uniform(0, 180),
            0,
            360,
            colour,
            max(1, thickness // 2),
            cv2.LINE_AA,
        )


def cracks(
    rng: np.random.Generator, img: np.ndarray, count: int, density: float, colour: RGB
) -> None:
    """Draw ``count`` thin random-walk cracks of about 10 cm steps."""
    h, w = img.shape[:2]
    for _ in range(count):
        pts = _random_walk(
            rng,
            np.array([rng.uniform(0, w), rng.uniform(0, h)]),
            int(rng.integers(4, 10)),
            0.12 * density,
        )
        cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA)


# --------------------------------------------------------------------------- materials


def _brick(
    rng: np.random.Generator, shape: tuple[int, int], density: float, colour: np.ndarray
) -> np.ndarray:
    tiles = tile_grid(shape, 0.075 * density, 0.25 * density, 0.5, 0.013 * density)
    tone = 1.0 + per_tile(rng, tiles, 0.1, 1)
    # A few over-fired (dark) bricks break the regularity of the bond.
    tone *= np.where(per_tile(rng, tiles, 1.0, 1) > 1.5, 0.62, 1.0)
    bricks = colour * tone + per_tile(rng, tiles, 0.025)
    mortar = (
        np.array([0.74, 0.71, 0.66])
        * (1.0 + 0.1 * value_noise(rng, shape, 0.3 * density, 2))[..., None]
    )
    img = np.where(tiles.joint[..., None], mortar, bricks)
    return img * (1.0 + 0.12 * value_noise(rng, shape, 1.2 * density, 4))[..., None]


def _stone(
    rng: np.random.Generator, shape: tuple[int, int], density: float, colour: np.ndarray
) -> np.ndarray:
    tiles = tile_grid(
        shape,
        rng.uniform(0.32, 0.45) * density,
        rng.uniform(0.6, 0.9) * density,
        0.5,
        0.02 * density,
    )
    tone = (
        1.0
        + per_tile(rng, tiles, 0.07, 1)
        + 0.07 * value_noise(rng, shape, 0.15 * density, 3)[..., None]
    )
    # Bevel: blocks catch light on the top edge and are shadowed along the bottom.
    bevel = (
        1.0
        + 0.12 * np.exp(-tiles.fy / 0.08)[..., None]
        - 0.15 * np.exp(-(1.0 - tiles.fy) / 0.06)[..., None]
    )
    img = colour * tone * bevel
    img = np.where(tiles.joint[..., None], colour * 0.55, img)
    return img * (1.0 + 0.1 * value_noise(rng, shape, 2.0 * density, 4))[..., None]


def _plaster(
    rng: np.random.Generator, shape: tuple[int, int], density: float, colour: np.ndarray
) -> np.ndarray:
    mottle = (
        0.07 * value_noise(rng, shape, 1.5 * density, 3)
        + 0.1 * value_noise(rng, shape, 0.25 * density, 3)
        + grain(rng, shape, 0.02)
    )
    # Rain streaks: noise stretched vertically, darkening only.
    streaks = np.clip(value_noise(rng, shape, (1.5 * density, 0.12 * density), 3), 0.0, None) * 0.18
    img = colour * (1.0 + mottle - streaks)[..., None]
    h, w = shape
    for _ in range(int(h * w / (4.0 * density * density))):  # patched-up repairs
        y0, x0 = rng.uniform(0, h), rng.uniform(0, w)
        img[
            region(
                img,
                y0,
                y0 + rng.uniform(0.2, 0.9) * density,
                x0,
                x0 + rng.uniform(0.2, 1.2) * density,
            )
        ] *= rng.uniform(0.85, 1.12)
    cracks(rng, img, int(rng.integers(2, 7)), density, tuple(colour * 0.55))
    return img


MATERIALS = {"brick": _brick, "stone": _stone, "plaster": _plaster}
MATERIAL_COLOURS = {"brick": _BRICK, "stone": _STONE, "plaster": _PLASTER}


def posters(
    rng: np.random.Generator, img: np.ndarray, count: int, base_row: float, density: float
) -> None:
    """Paste posters (lettered header, coloured discs) 1.2-2.2 m above texel row ``base_row``."""
    w = img.shape[1]
    for _ in range(count):
        ph, pw = round(rng.uniform(0.6, 1.0) * density), round(rng.uniform(0.4, 0.7) * density)
        y0, x0 = base_row - rng.uniform(1.2, 2.2) * density, rng.uniform(0, max(w - pw, 1))
        area = region(img, y0, y0 + ph, x0, x0 + pw)
        rh, rw = area[0].stop - area[0].start, area[1].stop - area[1].start
        if rh < 8 or rw < 8:
            continue
        bg = pick(rng, PAINT + FABRICS, 0.08)
        poster = np.empty((rh, rw, 3), np.float32)
        poster[:] = bg
        poster[: rh // 3] = text_patch(rng, rh // 3, rw, bg, contrasting(rng, bg))
        for _ in range(3):
            centre = (round(rng.uniform(0, rw)), round(rng.uniform(rh / 3, rh)))
            cv2.circle(
                poster,
                centre,
                round(rng.uniform(0.1, 0.3) * rw),
                tuple(float(c) for c in pick(rng, PAINT)),
                -1,
                cv2.LINE_AA,
            )
        img[area] = poster
