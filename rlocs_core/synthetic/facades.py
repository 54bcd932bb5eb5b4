"""Building faces: wall material, window grid with frames, sills, shutters and varied panes,
shop fronts with lettered signs and awnings, graffiti, posters, cornice and drainpipe.

Each building draws a :class:`FacadeStyle` once and every face of it is generated from that
style with its own random details, so facades are distinct from one another (for retrieval)
while a building stays coherent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlocs_core.synthetic import patterns as pt
from rlocs_core.synthetic.textures import Texture

#: Texels per metre on street-facing facades and on side walls (seen only through gaps).
FACADE_DENSITY = 64.0
SIDE_DENSITY = 40.0

_SHUTTERS = ((0.2, 0.41, 0.3), (0.3, 0.36, 0.56), (0.56, 0.36, 0.2), (0.76, 0.73, 0.6))


@dataclass(frozen=True, eq=False)
class FacadeStyle:
    """Per-building architectural choices, shared by all faces of a building."""

    material: str
    wall: np.ndarray
    trim: np.ndarray
    frame: np.ndarray
    shutters: np.ndarray | None
    floor_height: float
    ground_height: float
    window: tuple[float, float]
    bay: float
    bands: bool
    mullions: bool


def random_facade_style(rng: np.random.Generator) -> FacadeStyle:
    """Draw a building style (material, colours, window grid)."""
    material = str(rng.choice(list(pt.MATERIALS)))
    return FacadeStyle(
        material=material,
        wall=pt.pick(rng, pt.MATERIAL_COLOURS[material], 0.06),
        trim=pt.pick(rng, pt.TRIM),
        frame=pt.pick(rng, pt.FRAMES, 0.03),
        shutters=pt.pick(rng, _SHUTTERS) if rng.random() < 0.35 else None,
        floor_height=float(rng.uniform(2.9, 3.4)),
        ground_height=float(rng.uniform(3.6, 4.3)),
        window=(float(rng.uniform(0.9, 1.4)), float(rng.uniform(1.3, 1.8))),
        bay=float(rng.uniform(2.1, 3.0)),
        bands=bool(rng.random() < 0.5),
        mullions=bool(rng.random() < 0.7),
    )


def _glass(
    rng: np.random.Generator, h: int, w: int, density: float
) -> tuple[np.ndarray, np.ndarray]:
    """Window pane content (reflections, curtains or blinds) and its relative glow when lit."""
    yy = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None]
    xx = np.linspace(0.0, 1.0, w, dtype=np.float32)[None, :]
    tint = rng.uniform(0.08, 0.22)
    streak = np.clip(
        1.0 - np.abs(xx + rng.uniform(0.4, 1.4) * yy - rng.uniform(-0.3, 1.5)) / 0.12, 0.0, 1.0
    )
    level = tint * (1.0 + 0.7 * (1.0 - yy)) + streak * rng.uniform(0.1, 0.35)
    img = level[..., None] * np.array([0.84, 0.92, 1.0])
    glow = np.ones((h, w), np.float32)
    kind = rng.choice(["dark", "curtains", "blinds"], p=[0.35, 0.45, 0.2])
    fabric = pt.pick(rng, pt.FABRICS, 0.05)
    cols = np.arange(w)[None, :]
    if kind == "curtains":
        left, right = rng.uniform(0.0, 0.5, 2) * rng.integers(0, 2, 2)
        cover = (xx < max(left, 0.12)) | (xx > 1.0 - right)
        folds = 0.78 + 0.22 * np.sin(
            2 * np.pi * cols / max(0.08 * density, 2.0) + rng.uniform(0, 6)
        )
        curtain = fabric * (folds * (0.85 + 0.15 * yy))[..., None]
        img = np.where(cover[..., None], curtain, img)
        glow = np.where(cover, 0.6, glow)
    elif kind == "blinds":
        cover = np.broadcast_to(yy < rng.uniform(0.3, 1.0), (h, w))
        rows = np.arange(h)[:, None]
        slats = 0.8 + 0.2 * ((rows // max(round(0.045 * density), 2)) % 2)
        img = np.where(cover[..., None], fabric * slats[..., None] * 0.9, img)
        glow = np.where(cover, 0.45, glow)
    return img, glow


def _window(
    rng: np.random.Generator,
    img: np.ndarray,
    emission: np.ndarray,
    rect: tuple[float, float, float, float],
    style: FacadeStyle,
    density: float,
    lit_probability: float,
) -> None:
    """Draw a framed window (lintel, sill, shutters, mullions, glass) into img / emission."""
    y0, y1, x0, x1 = rect
    m = density
    if style.material != "plaster":
        img[pt.region(img, y0 - 0.14 * m, y0, x0 - 0.06 * m, x1 + 0.06 * m)] = (
            style.trim * rng.uniform(0.9, 1.05)
        )
    if style.shutters is not None:
        half = (x1 - x0) / 2
        slat = max(round(0.05 * m), 2)
        for sx0 in (x0 - half - 0.04 * m, x1 + 0.04 * m):
            region = pt.region(img, y0, y1, sx0, sx0 + half)
            rows = np.arange(region[0].start, region[0].stop)[:, None, None]
            img[region] = style.shutters * (0.82 + 0.18 * ((rows // slat) % 2))
    img[pt.region(img, y0, y1, x0, x1)] = style.frame
    inset = max(round(0.07 * m), 1)
    gy, gx = pt.region(img, y0 + inset, y1 - inset, x0 + inset, x1 - inset)
    if gy.stop <= gy.start or gx.stop <= gx.start:
        return
    pane, glow = _glass(rng, gy.stop - gy.start, gx.stop - gx.start, m)
    img[gy, gx] = pane
    if rng.random() < lit_probability:
        emission[gy, gx] = glow * rng.uniform(0.5, 1.0)
    if style.mullions:
        bar = max(round(0.045 * m), 1)
        cx = (gx.start + gx.stop) // 2
        ty = gy.start + int(0.32 * (gy.stop - gy.start))
        for region in (
            pt.region(img, gy.start, gy.stop, cx - bar / 2, cx + bar / 2),
            pt.region(img, ty - bar / 2, ty + bar / 2, gx.start, gx.stop),
        ):
            img[region] = style.frame
            emission[region] = 0.0
    sill = pt.region(img, y1, y1 + 0.06 * m, x0 - 0.07 * m, x1 + 0.07 * m)
    img[sill] = style.trim
    img[pt.region(img, y1 + 0.06 * m, y1 + 0.11 * m, x0 - 0.07 * m, x1 + 0.07 * m)] *= 0.72


def _shop(
    rng: np.random.Generator,
    img: np.ndarray,
    emission: np.ndarray,
    x0: float,
    x1: float,
    base_row: float,
    density: float,
) -> None:
    """One shop unit: display window with goods, door, optional awning and a lettered sign."""
    m = density
    door_w = 1.0 * m
    door_left = rng.random() < 0.5
    dx0 = x0 if door_left else x1 - door_w
    wx0, wx1 = (x0 + door_w + 0.2 * m, x1) if door_left else (x0, x1 - door_w - 0.2 * m)
    frame = pt.pick(rng, pt.FRAMES, 0.03)
    _shop_door(rng, img, frame, dx0, dx0 + door_w, base_row, m)
    wy0 = base_row - 2.7 * m
    if _shop_window(rng, img, emission, frame, (wy0, base_row - 0.5 * m, wx0, wx1), m):
        _shop_sign(rng, img, emission, wy0, wx0, wx1, m)


def _shop_door(rng: np.random.Generator, img: np.ndarray, frame: np.ndarray, dx0: float,
               dx1: float, base_row: float, m: float) -> None:
    """A dark panelled leaf in a frame."""
    img[pt.region(img, base_row - 2.3 * m, base_row, dx0, dx1)] = frame
    leaf = pt.pick(rng, ((0.25, 0.15, 0.1), (0.12, 0.12, 0.14), (0.3, 0.32, 0.3)), 0.03)
    img[pt.region(img, base_row - 2.2 * m, base_row, dx0 + 0.08 * m, dx1 - 0.08 * m)] = leaf
    for py in (-2.05, -1.1):
        panel = pt.region(img, base_row + py * m, base_row + (py + 0.8) * m, dx0 + 0.2 * m,
                          dx1 - 0.2 * m)
        img[panel] = leaf * 1.4


def _shop_window(rng: np.random.Generator, img: np.ndarray, emission: np.ndarray,
                 frame: np.ndarray, box: tuple[float, float, float, float], m: float) -> bool:
    """A display window with goods on shelves, lit or not; False where it has no glass."""
    wy0, wy1, wx0, wx1 = box
    img[pt.region(img, wy0, wy1, wx0, wx1)] = frame
    gy, gx = pt.region(img, wy0 + 0.08 * m, wy1 - 0.08 * m, wx0 + 0.08 * m, wx1 - 0.08 * m)
    if gy.stop <= gy.start or gx.stop <= gx.start:
        return False
    pane, _ = _glass(rng, gy.stop - gy.start, gx.stop - gx.start, m)
    pane = np.ascontiguousarray(pane)
    ph, pw = pane.shape[:2]
    for _ in range(int(rng.integers(8, 25))):
        cy, cx = rng.uniform(0.45, 0.95) * ph, rng.uniform(0.05, 0.95) * pw
        sh, sw = rng.uniform(0.1, 0.35) * m, rng.uniform(0.1, 0.4) * m
        pane[pt.region(pane, cy - sh, cy, cx - sw / 2, cx + sw / 2)] = pt.pick(
            rng, pt.PAINT + pt.FABRICS, 0.08
        )
    img[gy, gx] = pane
    if rng.random() < 0.75:
        emission[gy, gx] = rng.uniform(0.7, 1.0)
    return True


def _shop_sign(rng: np.random.Generator, img: np.ndarray, emission: np.ndarray, wy0: float,
               wx0: float, wx1: float, m: float) -> None:
    """An optional striped awning over the window, and a lettered sign above both."""
    top = wy0
    if rng.random() < 0.35:
        awning = pt.region(img, wy0 - 0.45 * m, wy0, wx0 - 0.1 * m, wx1 + 0.1 * m)
        cols = np.arange(awning[1].start, awning[1].stop)[None, :, None]
        a, b = pt.pick(rng, pt.PAINT), pt.pick(rng, pt.FABRICS)
        img[awning] = np.where((cols // max(round(0.25 * m), 2)) % 2 == 0, a, b)
        top = wy0 - 0.45 * m
    sign_h = rng.uniform(0.45, 0.65) * m
    sign_w = (wx1 - wx0) * rng.uniform(0.6, 0.95)
    sx0 = wx0 + rng.uniform(0.0, 1.0) * ((wx1 - wx0) - sign_w)
    sign = pt.region(img, top - 0.1 * m - sign_h, top - 0.1 * m, sx0, sx0 + sign_w)
    sh, sw = sign[0].stop - sign[0].start, sign[1].stop - sign[1].start
    if sh > 4 and sw > 8:
        bg = pt.pick(rng, pt.PAINT + pt.FABRICS, 0.05)
        img[sign] = pt.text_patch(rng, sh, sw, bg, pt.contrasting(rng, bg))
        if rng.random() < 0.5:
            emission[sign] = 0.8


def _street_level(
    rng: np.random.Generator,
    img: np.ndarray,
    emission: np.ndarray,
    style: FacadeStyle,
    shops: bool,
    bays: list[float],
    density: float,
    lit: float,
) -> None:
    """Plinth, splash dirt, graffiti and posters, then shop units or ground-floor windows."""
    m = density
    h, w = img.shape[:2]
    img[pt.region(img, h - rng.uniform(0.35, 0.6) * m, h, 0, w)] *= 0.78
    height = (h - np.arange(h, dtype=np.float32)) / m
    noise = pt.value_noise(rng, (h, w), 0.5 * m, 3)
    img *= (1.0 - 0.3 * np.exp(-height / 0.7)[:, None] * (0.6 + 0.4 * noise))[..., None]
    pt.scribbles(rng, img, (h - 2.2 * m, h - 0.3 * m, 0, w), int(rng.integers(1, 5)), m)
    pt.posters(rng, img, int(rng.integers(0, 3)), h, m)
    if shops:
        x = rng.uniform(0.2, 0.6) * m
        while x < w - 2.8 * m:
            unit = min(rng.uniform(3.5, 6.5) * m, w - x - 0.2 * m)
            _shop(rng, img, emission, x, x + unit, h, m)
            x += unit + rng.uniform(0.3, 0.9) * m
        return
    ww, wh = style.window[0] * m, style.window[1] * m
    for cx in bays:
        if rng.random() < 0.85:
            top = h - (1.0 * m + wh)
            _window(rng, img, emission, (top, top + wh, cx - ww / 2, cx + ww / 2), style, m, lit)


def _upper_floors(
    rng: np.random.Generator,
    img: np.ndarray,
    emission: np.ndarray,
    style: FacadeStyle,
    bays: list[float],
    density: float,
    lit: float,
) -> None:
    """One row of windows per storey that fits, with optional string courses between."""
    m = density
    h, w = img.shape[:2]
    ww, wh = style.window[0] * m, style.window[1] * m
    floor = style.ground_height
    while floor + style.floor_height <= h / m - 0.5:
        if style.bands:
            band = pt.region(img, h - (floor + 0.15) * m, h - floor * m, 0, w)
            tone = 1.0 + 0.05 * pt.value_noise(rng, (band[0].stop - band[0].start, w), 0.3 * m, 2)
            img[band] = style.trim * tone[..., None]
        for cx in bays:
            if rng.random() < 0.93:  # the occasional blind bay breaks the grid's periodicity
                top = h - (floor + 0.85 + style.window[1]) * m
                _window(
                    rng, img, emission, (top, top + wh, cx - ww / 2, cx + ww / 2), style, m, lit
                )
        floor += style.floor_height


def _cornice_and_drainpipe(
    rng: np.random.Generator, img: np.ndarray, style: FacadeStyle, density: float
) -> None:
    m = density
    h, w = img.shape[:2]
    # Cornice with dentils and a shadow line under it.
    cornice = rng.uniform(0.3, 0.5) * m
    img[: round(cornice)] = style.trim
    dentil = pt.region(img, cornice, cornice + 0.12 * m, 0, w)
    cols = np.arange(w)[None, :, None]
    img[dentil] = np.where((cols // max(round(0.12 * m), 2)) % 2 == 0, style.trim, style.trim * 0.7)
    img[pt.region(img, cornice + 0.12 * m, cornice + 0.2 * m, 0, w)] *= 0.7
    # Drainpipe near one edge: a shaded cylinder with brackets every two metres.
    px = rng.uniform(0.15, 0.5) * m if rng.random() < 0.5 else w - rng.uniform(0.25, 0.6) * m
    pipe = pt.region(img, 0, h, px, px + 0.1 * m)
    pw = pipe[1].stop - pipe[1].start
    if pw > 0:
        across = np.sin(np.linspace(0.2, np.pi - 0.2, pw))[None, :, None]
        img[pipe] = np.array([0.45, 0.45, 0.47]) * (0.6 + 0.5 * across)
        for row in np.arange(h - m, 0, -2.0 * m):
            img[pt.region(img, row, row + 0.05 * m, px - 0.03 * m, px + 0.13 * m)] *= 0.5


def facade_texture(
    rng: np.random.Generator,
    width_m: float,
    height_m: float,
    style: FacadeStyle,
    shops: bool,
    density: float = FACADE_DENSITY,
) -> Texture:
    """A building face: wall material, window grid, shops or doors, signs, graffiti."""
    m = density
    h, w = pt.texel_shape(width_m, height_m, m)
    img = pt.MATERIALS[style.material](rng, (h, w), m, style.wall).astype(np.float32)
    emission = np.zeros((h, w), np.float32)
    n_bays = max(1, int((width_m - 0.6) // style.bay))
    margin = (width_m - n_bays * style.bay) / 2.0
    bays = [(margin + (k + 0.5) * style.bay) * m for k in range(n_bays)]
    lit = rng.uniform(0.25, 0.6)  # share of lit windows at night
    _street_level(rng, img, emission, style, shops, bays, m, lit)
    _upper_floors(rng, img, emission, style, bays, m, lit)
    _cornice_and_drainpipe(rng, img, style, m)
    return Texture.from_srgb(
        np.clip(img + pt.grain(rng, (h, w), 0.012)[..., None], 0.0, 1.0), emission
    )
