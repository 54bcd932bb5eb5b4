"""Position priors: where a query was taken, from GNSS, EXIF GPS or the caller's odometry.

A prior narrows retrieval to the map images whose camera centre lies within its radius
(``localization.prior``: ``radius_sigmas`` standard deviations, at least ``min_radius_m``).
It never gives a pose: the candidates it leaves are matched and verified like any others,
and a query whose candidates give no verified pose fails, prior or not. A prior with no map
image within its radius is not used (the whole map is searched, and the record says so): a
wrong GNSS fix must not cost a query its pose.

GNSS and EXIF positions (WGS84) are used with a map whose frame is georeferenced: one built
by structure from motion and aligned to GNSS (``MapManifest.sfm.geographic_origin``, local
east-north-up metres). A caller's prior is in the map's own frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rlocs_core.config.settings import PriorSettings
from rlocs_core.errors import InputError
from rlocs_core.io.sessions import EXIF_GPS, Session, image_positions
from rlocs_core.maps.scene_map import SceneMap

CALLER = "caller"
GNSS = "gnss"
EXIF = "exif"


@dataclass(frozen=True, eq=False)
class PositionPrior:
    """A camera centre in the map's frame (metres) with its standard deviation, and where
    it came from (``caller``, ``gnss``, ``exif``)."""

    position: np.ndarray
    sigma_m: float
    source: str = CALLER

    def __post_init__(self) -> None:
        position = np.asarray(self.position, np.float64).reshape(-1)
        if position.shape != (3,) or not np.isfinite(position).all():
            raise InputError(f"a position prior is 3 finite coordinates in metres, not "
                             f"{self.position!r}")
        if not (np.isfinite(self.sigma_m) and self.sigma_m > 0):
            raise InputError(f"a position prior's standard deviation must be a positive "
                             f"number of metres, not {self.sigma_m!r}")
        object.__setattr__(self, "position", position)

    def radius_m(self, settings: PriorSettings) -> float:
        return max(settings.radius_sigmas * self.sigma_m, settings.min_radius_m)

    def near(self, scene_map: SceneMap, settings: PriorSettings) -> np.ndarray:
        """The indices of the map images whose camera centre is within the radius."""
        distances = np.linalg.norm(scene_map.image_centres - self.position, axis=1)
        return np.flatnonzero(distances <= self.radius_m(settings))


@dataclass(frozen=True, eq=False)
class PriorUse:
    """What a prior did to one query, as ``queries.json`` records it: the map images it left
    to retrieval (None: none was within its radius, so it was not used)."""

    prior: PositionPrior
    radius_m: float
    images_within: np.ndarray | None

    def to_json(self) -> dict[str, Any]:
        return {"source": self.prior.source, "position": self.prior.position.tolist(),
                "sigma_m": self.prior.sigma_m, "radius_m": self.radius_m,
                "used": self.images_within is not None,
                "images_within": (0 if self.images_within is None
                                  else len(self.images_within))}


def use_prior(prior: PositionPrior | None, scene_map: SceneMap,
              settings: PriorSettings) -> PriorUse | None:
    """The images ``prior`` leaves to retrieval; None without a prior or with priors off."""
    if prior is None or not settings.enabled:
        return None
    near = prior.near(scene_map, settings)
    return PriorUse(prior, prior.radius_m(settings), near if len(near) else None)


def gnss_prior(wgs84: tuple[float, float, float], scene_map: SceneMap, sigma_m: float,
               source: str = GNSS) -> PositionPrior | None:
    """A WGS84 (latitude, longitude, altitude) position in the map's frame, where the map is
    georeferenced (None where it is not)."""
    origin = geographic_origin(scene_map)
    if origin is None:
        return None
    import pymap3d  # the GNSS alignment's dependency; only georeferenced maps need it

    east, north, up = pymap3d.geodetic2enu(*wgs84, *origin)
    return PositionPrior(np.array([east, north, up], np.float64), sigma_m, source)


def geographic_origin(scene_map: SceneMap) -> tuple[float, float, float] | None:
    """The WGS84 origin of the map's east-north-up frame; None for a map in another frame."""
    sfm = scene_map.manifest.sfm
    return None if sfm is None or sfm.scale_source != "gnss" else sfm.geographic_origin


def session_priors(session: Session, scene_map: SceneMap,
                   settings: PriorSettings) -> dict[str, PositionPrior]:
    """The priors of a query session's images by name, from its GNSS records or else its
    photos' EXIF GPS: {} where the map is not georeferenced or priors are off."""
    if not settings.enabled or geographic_origin(scene_map) is None:
        return {}
    positions, read_from = image_positions(session)
    source = EXIF if read_from == EXIF_GPS else GNSS
    return {name: gnss_prior(position, scene_map, settings.gnss_sigma_m, source)
            for name, position in positions.items()}
