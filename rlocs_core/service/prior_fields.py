"""The position prior of an upload (docs/priors.md), from its form fields:

* ``prior_position``: the camera centre in the map's frame, metres (``x, y, z``), e.g. from
  the device's odometry once it has been localized;
* ``latitude``, ``longitude`` and optionally ``altitude``: a WGS84 fix, for a map aligned to
  GNSS (``MapManifest.sfm.geographic_origin``);
* ``prior_sigma_m``: the standard deviation of either (default ``localization.prior.
  gnss_sigma_m``).

With neither, the photo's EXIF GPS position is the prior where the map is georeferenced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rlocs_core.config.settings import PriorSettings
from rlocs_core.io.exif import read_exif
from rlocs_core.localization.prior import (
    CALLER,
    EXIF,
    GNSS,
    PositionPrior,
    geographic_origin,
    gnss_prior,
)
from rlocs_core.maps.scene_map import SceneMap
from rlocs_core.service.camera_fields import parse_numbers
from rlocs_core.service.errors import field_error


@dataclass(frozen=True)
class PriorFields:
    """The prior form fields as sent; None where a field was left out."""

    position: str | None = None
    latitude: float | None = None
    longitude: float | None = None
    altitude: float | None = None
    sigma_m: float | None = None

    def check(self) -> None:
        """A 422 for what is wrong before the image is read."""
        fix = (self.latitude, self.longitude)
        if (fix[0] is None) != (fix[1] is None):
            given, missing = ("latitude", "longitude") if fix[1] is None else (
                "longitude", "latitude")
            raise field_error(missing, f"{missing} is required with {given}",
                              code="missing_field")
        if self.position is not None and fix[0] is not None:
            raise field_error("prior_position", "give prior_position (the map's frame) or "
                              "latitude and longitude (WGS84), not both")
        if self.latitude is not None and not -90.0 <= self.latitude <= 90.0:
            raise field_error("latitude", f"latitude is {self.latitude}; give degrees in "
                              "[-90, 90]")
        if self.longitude is not None and not -180.0 <= self.longitude <= 180.0:
            raise field_error("longitude", f"longitude is {self.longitude}; give degrees in "
                              "[-180, 180]")
        if self.altitude is not None and not math.isfinite(self.altitude):
            raise field_error("altitude", f"altitude is {self.altitude}; give metres")
        if self.sigma_m is not None and not 0.0 < self.sigma_m <= 1e6:
            raise field_error("prior_sigma_m", f"prior_sigma_m is {self.sigma_m}; give the "
                              "prior's standard deviation in metres (above 0)")

    def prior(self, scene_map: SceneMap, settings: PriorSettings,
              data: bytes) -> PositionPrior | None:
        """The upload's prior: its fields', else its EXIF GPS position on a georeferenced
        map, else none. A WGS84 fix for a map in another frame is a 422."""
        sigma = settings.gnss_sigma_m if self.sigma_m is None else self.sigma_m
        if self.position is not None:
            values = parse_numbers(self.position, "prior_position", "[12.5, -3.0, 1.6]")
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise field_error("prior_position", f"prior_position is {values}; give 3 "
                                  "finite numbers, x, y, z in the map's frame, in metres")
            return PositionPrior(values, sigma, CALLER)
        if self.latitude is not None:
            if geographic_origin(scene_map) is None:
                raise field_error("latitude", "the map is not georeferenced (it was not "
                                  "aligned to GNSS), so a WGS84 fix cannot be placed in it; "
                                  "give prior_position in the map's frame, or leave it out")
            fix = (self.latitude, self.longitude, self.altitude or 0.0)
            return gnss_prior(fix, scene_map, sigma, GNSS)
        gps = read_exif(data).gps
        return None if gps is None else gnss_prior(gps, scene_map, sigma, EXIF)
