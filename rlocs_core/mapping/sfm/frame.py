"""The frame of a reconstruction: aligned to the session's given poses, or to its GNSS
positions in local east-north-up metres, or left as the mapper made it (arbitrary scale)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pycolmap
import pymap3d

from rlocs_core.config.settings import SfmSettings
from rlocs_core.errors import InputError
from rlocs_core.geometry import Pose
from rlocs_core.io.sessions import (
    TRAJECTORIES_FILE,
    Session,
    image_positions,
)

# A similarity has 7 degrees of freedom: three positions fix it, and RANSAC needs them.
MIN_REFERENCES = 3

ScaleSource = Literal["arbitrary", "gnss", "given_poses"]


@dataclass(frozen=True, eq=False)
class References:
    """Where the session's images are known to be: camera centres by image name, from the
    given poses (with their viewing directions), else from GNSS (with its WGS84 origin:
    latitude, longitude, altitude)."""

    source: ScaleSource
    centres: dict[str, np.ndarray]
    origin: tuple[float, float, float] | None = None
    axes: dict[str, np.ndarray] | None = None
    # Where the positions were read, for messages: a file, or the images' EXIF.
    read_from: str = ""


def session_references(session: Session, given: dict[str, Pose]) -> References:
    """The given poses' centres where there are any, else the GNSS positions (the session's
    GNSS records, else its photos' EXIF GPS) in east-north-up metres around their mean,
    else none."""
    if given:
        return References("given_poses", {name: pose.center for name, pose in given.items()},
                          axes={name: pose.rotation[2] for name, pose in given.items()},
                          read_from=str(session.root / TRAJECTORIES_FILE))
    named, read_from = image_positions(session)
    if not named:
        return References("arbitrary", {})
    wgs84 = np.array(list(named.values()))
    origin = tuple(float(v) for v in wgs84.mean(axis=0))
    east, north, up = pymap3d.geodetic2enu(wgs84[:, 0], wgs84[:, 1], wgs84[:, 2], *origin)
    enu = np.stack([east, north, up], axis=1)
    return References("gnss", dict(zip(named, enu, strict=True)), origin, read_from=read_from)


def align_to_references(model: pycolmap.Reconstruction, references: References,
                        settings: SfmSettings, session: Session) -> References:
    """Move ``model`` into the references' frame by a robust similarity of camera centres;
    with fewer than 3 registered references, leave it and say the scale is arbitrary. A
    model that disagrees with given poses once aligned is refused (``check_given_poses``)."""
    names = [image.name for image in model.images.values() if image.name in references.centres]
    if len(names) < MIN_REFERENCES:
        return References("arbitrary", {})
    max_error_m = settings.alignment_max_error_m
    options = _ransac(max_error_m)
    transform = pycolmap.align_reconstruction_to_locations(
        model, names, np.stack([references.centres[n] for n in names]), MIN_REFERENCES, options)
    if transform is not None:
        model.transform(transform)
        transform = transform if references.axes is None else _align_axes(
            model, references, names, options)
    if transform is None:
        raise InputError(
            f"mapping {session.root}: the positions of {len(names)} registered images in "
            f"{references.read_from} fit no similarity of the reconstruction within "
            f"{max_error_m} m; check them, or raise mapping.sfm.alignment_max_error_m")
    if references.axes is not None:
        check_given_poses(model, references, names, settings, session)
    return references


def check_given_poses(model: pycolmap.Reconstruction, references: References, names: list[str],
                      settings: SfmSettings, session: Session) -> None:
    """Refuse an aligned model whose pose of a posed image is further than the alignment
    bounds from the given one: by centres alone a wrong model (a nearly flat scene's
    two-fold ambiguity, too few images) can align as well as a right one, and its other
    images would be metres off."""
    images = {image.name: image for image in model.images.values()}
    offsets = {name: (float(np.linalg.norm(images[name].projection_center()
                                           - references.centres[name])),
                      _angle_deg(images[name].viewing_direction(), references.axes[name]))
               for name in names}
    worst = max(names, key=lambda name: max(offsets[name][0] / settings.alignment_max_error_m,
                                            offsets[name][1] / settings.alignment_max_error_deg))
    metres, degrees = offsets[worst]
    if metres > settings.alignment_max_error_m or degrees > settings.alignment_max_error_deg:
        raise InputError(
            f"mapping {session.root}: the reconstruction disagrees with the given pose of "
            f"{worst} in {session.root / TRAJECTORIES_FILE} by {metres:.2f} m and "
            f"{degrees:.1f} degrees once aligned (bounds mapping.sfm.alignment_max_error_m "
            f"{settings.alignment_max_error_m}, alignment_max_error_deg "
            f"{settings.alignment_max_error_deg}): the images are too few or see a nearly flat "
            "scene; add images seen from other places, or give every image's pose")


def _angle_deg(first: np.ndarray, second: np.ndarray) -> float:
    cosine = np.dot(first, second) / (np.linalg.norm(first) * np.linalg.norm(second))
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def _align_axes(model: pycolmap.Reconstruction, references: References, names: list[str],
                options: pycolmap.RANSACOptions) -> pycolmap.Sim3d | None:
    """Refine the alignment with a point ahead of each camera as well as its centre:
    centres along a street are nearly on a line, which leaves the turn about it free, and
    the given rotations fix it."""
    images = {image.name: image for image in model.images.values()}
    centres = np.stack([references.centres[name] for name in names])
    axes = np.stack([references.axes[name] for name in names])
    reach = float(np.median(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
    mapped = np.stack([images[name].projection_center() for name in names])
    ahead = np.stack([images[name].viewing_direction() for name in names])
    found = pycolmap.estimate_sim3d_robust(
        np.vstack([mapped, mapped + reach * ahead]), np.vstack([centres, centres + reach * axes]),
        options)
    transform = None if found is None else found["tgt_from_src"]
    if transform is not None:
        model.transform(transform)
    return transform


def _ransac(max_error_m: float) -> pycolmap.RANSACOptions:
    options = pycolmap.RANSACOptions()
    options.max_error = max_error_m
    options.random_seed = 0
    return options
