"""Camera paths through the street (world frame: z up, x along the street).

A walker goes up the street in the lane at y = -LANE and back down in the lane at y = +LANE,
at eye height, looking ahead-left (``LOOK_AHEAD`` off the walking direction, slightly up) at
the facades across the road; the first leg sees the +y facades, the second the -y facades.
Mapping images are evenly spaced along each leg (at most ``MAX_SPACING`` apart, so consecutive
images overlap by more than half). Queries are drawn inside each leg's mapping span, between
mapping positions, with their position perturbed by up to ~1 m and their orientation by a few
degrees, so every query overlaps with at least two mapping images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rlocs_core.geometry import Pose
from rlocs_core.synthetic.scene import StreetLayout

EYE_HEIGHT = 1.6
LANE = 2.0
LOOK_AHEAD = np.deg2rad(55.0)
PITCH = np.deg2rad(9.0)
MAX_SPACING = 4.0
END_MARGIN = 9.0
QUERY_MAX_OFFSET = 1.0


def camera_pose(centre: np.ndarray, yaw: float, pitch: float, roll: float = 0.0) -> Pose:
    """Pose of a camera at ``centre`` whose optical axis has heading ``yaw`` (radians from +x
    towards +y) and elevation ``pitch``, rolled by ``roll`` about the optical axis."""
    forward = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    c, s = np.cos(roll), np.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    # The rows of cam_from_world's rotation are the camera axes in world coordinates.
    rotation = np.stack([right, down, forward])
    return Pose(rotation, -rotation @ np.asarray(centre, dtype=np.float64))


@dataclass(frozen=True, eq=False)
class _Leg:
    lane_y: float
    heading: float
    xs: np.ndarray  # mapping positions along x, in walking order


def _legs(layout: StreetLayout, num_mapping: int) -> tuple[_Leg, _Leg]:
    """Split ``num_mapping`` (>= 2) images between the two legs, centred on the street."""
    counts = (num_mapping - num_mapping // 2, num_mapping // 2)
    centre = layout.length / 2.0
    legs = []
    for count, lane_y, heading in zip(counts, (-LANE, LANE), (0.0, np.pi), strict=True):
        spacing = min(MAX_SPACING, (layout.length - 2 * END_MARGIN) / max(count - 1, 1))
        offsets = (np.arange(count) - (count - 1) / 2.0) * spacing
        legs.append(_Leg(lane_y, heading, centre + np.cos(heading) * offsets))
    return legs[0], legs[1]


def mapping_poses(layout: StreetLayout, num_mapping: int, rng: np.random.Generator) -> list[Pose]:
    """Poses of the mapping images: first leg then second leg, with small jitter."""
    poses = []
    for leg in _legs(layout, num_mapping):
        for x in leg.xs:
            centre = np.array([x, leg.lane_y, EYE_HEIGHT]) + rng.normal(0.0, [0.1, 0.1, 0.03])
            yaw = leg.heading + LOOK_AHEAD + rng.normal(0.0, np.deg2rad(3.0))
            poses.append(
                camera_pose(
                    centre,
                    yaw,
                    PITCH + rng.normal(0.0, np.deg2rad(1.5)),
                    rng.normal(0.0, np.deg2rad(0.7)),
                )
            )
    return poses


def query_poses(
    layout: StreetLayout, num_mapping: int, count: int, rng: np.random.Generator
) -> list[Pose]:
    """``count`` query poses alternating between the legs, stratified along each leg's span."""
    legs = _legs(layout, num_mapping)
    per_leg = (count - count // 2, count // 2)
    poses = []
    for k in range(count):
        leg, slot = legs[k % 2], k // 2
        fraction = (slot + rng.uniform(0.2, 0.8)) / per_leg[k % 2]
        x = leg.xs[0] + fraction * (leg.xs[-1] - leg.xs[0])
        offset = rng.normal(0.0, 0.4, 2)
        offset *= min(1.0, QUERY_MAX_OFFSET / max(float(np.linalg.norm(offset)), 1e-9))
        centre = np.array(
            [x + offset[0], leg.lane_y + offset[1], EYE_HEIGHT + rng.uniform(-0.1, 0.1)]
        )
        yaw = leg.heading + LOOK_AHEAD + rng.uniform(-1.0, 1.0) * np.deg2rad(6.0)
        pitch = PITCH + rng.uniform(-1.0, 1.0) * np.deg2rad(3.0)
        poses.append(camera_pose(centre, yaw, pitch, rng.uniform(-1.0, 1.0) * np.deg2rad(2.0)))
    return poses
