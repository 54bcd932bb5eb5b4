"""Scene geometry: a pedestrian street lined with textured buildings, trees, lamps and yards.

World frame (metres): **z up**, x along the street (from 0 to ``layout.length``), y across it
(the road spans |y| < ``road_half_width``, facades stand at |y| = ``facade_offset``). The
ground (road) is the plane z = 0; sidewalks and yards are raised by ``curb_height``.

Everything is made of planar textured parallelograms (:class:`Quad`). A quad is visible from
the side its normal points to (``two_sided`` quads from both), which lets the renderer cull
the hidden faces of closed boxes without changing what is seen.

Layout::

      +y   | yard | building | gap (hedge / fence / wall, yard, back wall) | building ...
           |------------------- sidewalk (trees, lamps) -------------------|
    x=0 end|========================== road ===============================| end x=L
  building |------------------- sidewalk (trees, lamps) -------------------| building
      -y   | yard | building | gap ...
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property, partial

import numpy as np

from rlocs_core.synthetic import facades
from rlocs_core.synthetic import textures as tx


class TrainId(IntEnum):
    """Cityscapes train ids used in the label images (255, "ignore", is never produced)."""

    ROAD = 0
    SIDEWALK = 1
    BUILDING = 2
    WALL = 3
    FENCE = 4
    POLE = 5
    VEGETATION = 8
    TERRAIN = 9
    SKY = 10


@dataclass(frozen=True, eq=False)
class Quad:
    """A textured parallelogram ``origin + a * edge_u + b * edge_v`` for a, b in [0, 1).

    Seen from its front, ``origin`` is the top-left corner, ``edge_u`` runs left to right
    along the texture columns and ``edge_v`` top to bottom along the texture rows, so the
    front normal is ``edge_v x edge_u`` and textures (including text) read correctly.
    """

    origin: np.ndarray
    edge_u: np.ndarray
    edge_v: np.ndarray
    texture: tx.Texture
    label: TrainId
    two_sided: bool = False

    @cached_property
    def normal(self) -> np.ndarray:
        """Unit normal on the visible (front) side."""
        n = np.cross(self.edge_v, self.edge_u)
        return n / np.linalg.norm(n)

    @cached_property
    def corners(self) -> np.ndarray:
        """The four corners (4, 3), in order around the boundary."""
        o, u, v = self.origin, self.edge_u, self.edge_v
        return np.stack([o, o + u, o + u + v, o + v])

    @cached_property
    def texel_density(self) -> float:
        """Texels per metre along u at mip level 0."""
        return self.texture.width / float(np.linalg.norm(self.edge_u))


@dataclass(frozen=True)
class StreetLayout:
    """Dimensions of the street (metres)."""

    length: float = 64.0
    road_half_width: float = 4.0
    facade_offset: float = 7.0
    curb_height: float = 0.12
    lot_depth: float = 10.0


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the renderer needs: geometry, sky, lighting, and the layout for trajectories."""

    quads: tuple[Quad, ...]
    sky: tx.Sky
    sun_direction: np.ndarray
    lamp_positions: np.ndarray
    layout: StreetLayout


def vertical_quad(
    left: tuple[float, float],
    right: tuple[float, float],
    bottom: float,
    top: float,
    texture: tx.Texture,
    label: TrainId,
    two_sided: bool = False,
) -> Quad:
    """Upright quad between ground points ``left`` and ``right`` (as seen from its front)."""
    (lx, ly), (rx, ry) = left, right
    return Quad(
        np.array([lx, ly, top]),
        np.array([rx - lx, ry - ly, 0.0]),
        np.array([0.0, 0.0, bottom - top]),
        texture,
        label,
        two_sided,
    )


def horizontal_quad(
    x: tuple[float, float],
    y: tuple[float, float],
    z: float,
    texture: tx.Texture,
    label: TrainId,
    facing_up: bool = True,
) -> Quad:
    """Axis-aligned horizontal quad over ``x`` x ``y`` at height ``z`` (u along +x)."""
    (x0, x1), (y0, y1) = x, y
    if facing_up:
        return Quad(
            np.array([x0, y1, z]),
            np.array([x1 - x0, 0.0, 0.0]),
            np.array([0.0, y0 - y1, 0.0]),
            texture,
            label,
        )
    return Quad(
        np.array([x0, y0, z]),
        np.array([x1 - x0, 0.0, 0.0]),
        np.array([0.0, y1 - y0, 0.0]),
        texture,
        label,
    )


class _Builder:
    """Accumulates the quads of one street; every random choice comes from ``rng``."""

    def __init__(self, rng: np.random.Generator, layout: StreetLayout) -> None:
        self.rng = rng
        self.layout = layout
        self.quads: list[Quad] = []
        self.lamps: list[np.ndarray] = []

    def box(
        self,
        x: tuple[float, float],
        y: tuple[float, float],
        z: tuple[float, float],
        faces: str,
        make_texture: Callable[[float, float], tx.Texture],
        label: TrainId,
    ) -> None:
        """Add the listed faces ('-x', '+x', '-y', '+y', '+z', '-z', comma separated) of a box.

        ``make_texture(width_m, height_m)`` makes each face's texture.
        """
        (x0, x1), (y0, y1), (z0, z1) = x, y, z
        sides = {
            "-y": ((x0, y0), (x1, y0)),
            "+y": ((x1, y1), (x0, y1)),
            "+x": ((x1, y0), (x1, y1)),
            "-x": ((x0, y1), (x0, y0)),
        }
        for face in faces.split(","):
            if face in sides:
                left, right = sides[face]
                width = float(np.hypot(right[0] - left[0], right[1] - left[1]))
                self.quads.append(
                    vertical_quad(left, right, z0, z1, make_texture(width, z1 - z0), label)
                )
            else:
                up = face == "+z"
                texture = make_texture(x1 - x0, y1 - y0)
                self.quads.append(
                    horizontal_quad(x, y, z1 if up else z0, texture, label, facing_up=up)
                )

    def ground(self) -> None:
        lay, rng = self.layout, self.rng
        length, road, facade, curb = (
            lay.length,
            lay.road_half_width,
            lay.facade_offset,
            lay.curb_height,
        )
        self.quads.append(
            horizontal_quad(
                (0.0, length),
                (-road, road),
                0.0,
                tx.road_texture(rng, length, 2 * road),
                TrainId.ROAD,
            )
        )
        for side in (1.0, -1.0):
            inner, outer = sorted((side * road, side * facade))
            self.quads.append(
                horizontal_quad(
                    (0.0, length),
                    (inner, outer),
                    curb,
                    tx.sidewalk_texture(rng, length, facade - road),
                    TrainId.SIDEWALK,
                )
            )
            kerb_ends = ((0.0, side * road), (length, side * road))
            left, right = kerb_ends if side > 0 else kerb_ends[::-1]
            self.quads.append(
                vertical_quad(
                    left, right, 0.0, curb, tx.concrete_texture(rng, length, curb), TrainId.SIDEWALK
                )
            )
            yard = sorted((side * facade, side * (facade + lay.lot_depth)))
            self.quads.append(
                horizontal_quad(
                    (0.0, length),
                    (yard[0], yard[1]),
                    curb,
                    tx.grass_texture(rng, length, lay.lot_depth),
                    TrainId.TERRAIN,
                )
            )

    def buildings(self, side: float) -> list[tuple[float, float]]:
        """One row of buildings; returns the gaps (x ranges) left between them."""
        lay, rng = self.layout, self.rng
        y_range = sorted((side * lay.facade_offset, side * (lay.facade_offset + lay.lot_depth)))
        front = "-y" if side > 0 else "+y"
        gaps: list[tuple[float, float]] = []
        x = 0.0
        while x < lay.length:
            width = min(rng.uniform(9.0, 15.0), lay.length - x)
            if lay.length - (x + width) < 5.0:  # no sliver at the end of the street
                width = lay.length - x
            style = facades.random_facade_style(rng)
            height = (
                style.ground_height
                + rng.choice([1, 2, 3], p=[0.35, 0.4, 0.25]) * style.floor_height
                + rng.uniform(0.7, 1.2)
            )
            shops = bool(rng.random() < 0.6)
            self.box(
                (x, x + width),
                y_range,
                (0.0, height),
                front,
                partial(facades.facade_texture, rng, style=style, shops=shops),
                TrainId.BUILDING,
            )
            self.box(
                (x, x + width),
                y_range,
                (0.0, height),
                "-x,+x",
                partial(
                    facades.facade_texture,
                    rng,
                    style=style,
                    shops=False,
                    density=facades.SIDE_DENSITY,
                ),
                TrainId.BUILDING,
            )
            x += width
            if x < lay.length - 12.0 and rng.random() < 0.65:
                gap = rng.uniform(3.0, 5.0)
                gaps.append((x, x + gap))
                x += gap
        return gaps

    def end_buildings(self) -> None:
        lay, rng = self.layout, self.rng
        span = (-lay.facade_offset, lay.facade_offset)
        for x, face in ((-lay.lot_depth, "+x"), (lay.length, "-x")):
            style = facades.random_facade_style(rng)
            shops = bool(rng.random() < 0.6)
            height = (
                style.ground_height
                + rng.integers(1, 3) * style.floor_height
                + rng.uniform(0.7, 1.2)
            )
            self.box(
                (x, x + lay.lot_depth),
                span,
                (0.0, height),
                face,
                partial(facades.facade_texture, rng, style=style, shops=shops),
                TrainId.BUILDING,
            )

    def gap(self, side: float, x0: float, x1: float) -> None:
        """A yard between buildings: back wall, something along the street line, maybe a tree."""
        lay, rng = self.layout, self.rng
        facade, curb = lay.facade_offset, lay.curb_height
        back = side * (facade + lay.lot_depth)
        ends = ((x0, back), (x1, back))
        left, right = ends if side > 0 else ends[::-1]
        top = rng.uniform(2.5, 4.0)
        self.quads.append(
            vertical_quad(
                left, right, curb, top, tx.wall_texture(rng, x1 - x0, top - curb), TrainId.WALL
            )
        )
        front_face = "-y" if side > 0 else "+y"
        kind = rng.choice(["hedge", "fence", "wall"], p=[0.4, 0.3, 0.3])
        if kind == "hedge":
            depth = sorted((side * (facade + 0.05), side * (facade + 0.9)))
            self.box(
                (x0 + 0.1, x1 - 0.1),
                depth,
                (curb, curb + rng.uniform(1.0, 1.5)),
                f"{front_face},-x,+x,+z",
                partial(tx.foliage_texture, rng, crown=False),
                TrainId.VEGETATION,
            )
        elif kind == "fence":
            y = side * (facade + 0.05)
            self.quads.append(
                vertical_quad(
                    (x0, y),
                    (x1, y),
                    curb,
                    curb + 1.6,
                    tx.fence_texture(rng, x1 - x0, 1.6),
                    TrainId.FENCE,
                    two_sided=True,
                )
            )
        else:
            depth = sorted((side * facade, side * (facade + 0.35)))
            self.box(
                (x0, x1),
                depth,
                (curb, curb + rng.uniform(0.9, 1.3)),
                f"{front_face},-x,+x,+z",
                partial(tx.wall_texture, rng),
                TrainId.WALL,
            )
        if rng.random() < 0.8:
            self.tree((x0 + x1) / 2, side * (facade + rng.uniform(3.0, 7.0)))

    def tree(self, x: float, y: float) -> None:
        """Trunk box plus two crossed, two-sided crown billboards with a leaf cut-out."""
        rng, curb = self.rng, self.layout.curb_height
        trunk = rng.uniform(2.2, 3.0)
        r = rng.uniform(0.12, 0.18)
        self.box(
            (x - r, x + r),
            (y - r, y + r),
            (curb, curb + trunk),
            "-x,+x,-y,+y",
            partial(tx.bark_texture, rng),
            TrainId.VEGETATION,
        )
        width, height = rng.uniform(3.0, 4.2), rng.uniform(3.0, 4.0)
        bottom = curb + trunk - 0.7
        for left, right in (
            ((x - width / 2, y), (x + width / 2, y)),
            ((x, y - width / 2), (x, y + width / 2)),
        ):
            self.quads.append(
                vertical_quad(
                    left,
                    right,
                    bottom,
                    bottom + height,
                    tx.foliage_texture(rng, width, height, crown=True),
                    TrainId.VEGETATION,
                    two_sided=True,
                )
            )

    def lamp(self, x: float, side: float) -> None:
        """Street lamp: pole, arm over the road and a head whose underside glows at night."""
        rng, curb = self.rng, self.layout.curb_height
        y = side * (self.layout.road_half_width + 0.4)
        height = 5.0
        r = 0.07
        self.box(
            (x - r, x + r),
            (y - r, y + r),
            (curb, curb + height),
            "-x,+x,-y,+y",
            partial(tx.metal_texture, rng),
            TrainId.POLE,
        )
        tip = y - side * 1.3
        arm_y = sorted((y, tip))
        top = curb + height
        self.box(
            (x - 0.04, x + 0.04),
            (arm_y[0], arm_y[1]),
            (top - 0.1, top),
            "-x,+x,-z",
            partial(tx.metal_texture, rng),
            TrainId.POLE,
        )
        head_y = (tip - 0.25, tip + 0.25)
        self.box(
            (x - 0.15, x + 0.15),
            head_y,
            (top - 0.2, top),
            "-x,+x,-y,+y",
            partial(tx.metal_texture, rng),
            TrainId.POLE,
        )
        self.box(
            (x - 0.15, x + 0.15),
            head_y,
            (top - 0.2, top),
            "-z",
            lambda _w, _h: tx.lamp_glass_texture(),
            TrainId.POLE,
        )
        self.lamps.append(np.array([x, tip, top - 0.3]))

    def sidewalk_furniture(self, side: float) -> None:
        """Trees along the sidewalk, street lamps in between."""
        lay, rng = self.layout, self.rng
        lamp_xs = np.arange(rng.uniform(5.0, 9.0), lay.length - 3.0, rng.uniform(14.0, 18.0))
        for x in lamp_xs:
            self.lamp(float(x), side)
        x = rng.uniform(3.0, 7.0)
        while x < lay.length - 3.0:
            if np.min(np.abs(lamp_xs - x)) > 2.0:
                self.tree(x, side * (lay.facade_offset - 1.4))
            x += rng.uniform(6.5, 10.0)


def build_scene(rng: np.random.Generator, layout: StreetLayout | None = None) -> Scene:
    """Generate a random street; the same generator state always gives the same scene."""
    layout = layout or StreetLayout()
    builder = _Builder(rng, layout)
    builder.ground()
    builder.end_buildings()
    for side in (1.0, -1.0):
        for x0, x1 in builder.buildings(side):
            builder.gap(side, x0, x1)
        builder.sidewalk_furniture(side)
    sun = np.array([0.45, -0.35, 0.82]) + rng.uniform(-0.05, 0.05, 3)
    return Scene(
        quads=tuple(builder.quads),
        sky=tx.sky_model(rng),
        sun_direction=sun / np.linalg.norm(sun),
        lamp_positions=np.array(builder.lamps).reshape(-1, 3),
        layout=layout,
    )
