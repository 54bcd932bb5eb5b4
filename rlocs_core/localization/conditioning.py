"""Conditioning by measurement: whether a query is dark or noisy, from its own pixels.

Two statistics of the grey image (0-255), both robust to what a scene happens to contain:

* ``luminance``: the median grey level; a night frame exposed for its lamps is mostly dark;
* ``noise``: a robust estimate of the noise's standard deviation, 1.4826 times the median
  absolute value of the image filtered by Immerkær's noise mask (a second difference
  that cancels any locally planar intensity), divided by the mask's gain, sqrt(36). Texture
  and edges cover a minority of the pixels, so the median reads the noise under them.

The thresholds that make a query "night" are recipe settings
(``localization.escalation.conditioning``), chosen from these statistics measured on day,
night and relit queries (docs/night.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rlocs_core.config.settings import ConditioningSettings

# Immerkær (1996): the difference of two Laplacians, zero on any locally planar image.
_NOISE_MASK = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
_NOISE_GAIN = 6.0  # sqrt of the sum of the mask's squared weights (36)
_MAD_TO_SIGMA = 1.4826  # the MAD of a Gaussian, in standard deviations


@dataclass(frozen=True)
class QueryStatistics:
    """What the conditioning trigger reads from a query image."""

    luminance: float  # median grey level, 0-255
    noise: float  # estimated noise standard deviation, grey levels

    def to_json(self) -> dict[str, float]:
        return {"luminance": self.luminance, "noise": self.noise}


def query_statistics(pixels: np.ndarray) -> QueryStatistics:
    """The median luminance and the robust noise estimate of an RGB uint8 image."""
    grey = cv2.cvtColor(pixels, cv2.COLOR_RGB2GRAY) if pixels.ndim == 3 else pixels
    residual = cv2.filter2D(grey.astype(np.float32), -1, _NOISE_MASK,
                            borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    noise = _MAD_TO_SIGMA * float(np.median(np.abs(residual))) / _NOISE_GAIN
    return QueryStatistics(float(np.median(grey)), noise)


def needs_conditioning(statistics: QueryStatistics, settings: ConditioningSettings) -> bool:
    """A query is conditioned when it is dark or noisy by the recipe's thresholds."""
    return (statistics.luminance <= settings.max_luminance
            or statistics.noise >= settings.min_noise)
