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

# Immerkær (1996): the difference of two Laplacians, zero on any locally planar image; it is
# the outer product of the second difference with itself.
_SECOND_DIFFERENCE = np.array([1, -2, 1], np.float32)
_MAX_RESIDUAL = 16 * 255  # the sum of the mask's absolute weights, times the largest pixel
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
    # The mask is separable, [1, -2, 1] by [1, -2, 1], with integer weights: on 8-bit pixels
    # the residual is an integer within +-16 * 255, so both medians are read from histograms
    # (a tenth of np.median's cost: about 10 ms on a 1536x1024 query).
    residual = cv2.sepFilter2D(grey, cv2.CV_16S, _SECOND_DIFFERENCE, _SECOND_DIFFERENCE,
                               borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    magnitude = np.abs(residual).astype(np.uint16)
    noise = _MAD_TO_SIGMA * _histogram_median(magnitude, _MAX_RESIDUAL + 1) / _NOISE_GAIN
    return QueryStatistics(_histogram_median(grey, 256), noise)


def _histogram_median(values: np.ndarray, bins: int) -> float:
    """``np.median`` of 8- or 16-bit unsigned values below ``bins``, from their histogram."""
    histogram = cv2.calcHist([np.ascontiguousarray(values)], [0], None, [bins], [0, bins])
    cumulative = np.cumsum(histogram.ravel().astype(np.int64))
    count = int(cumulative[-1])

    def order_statistic(k: int) -> int:  # the k-th smallest value, 0-based
        return int(np.searchsorted(cumulative, k, side="right"))

    return (order_statistic((count - 1) // 2) + order_statistic(count // 2)) / 2.0


def needs_conditioning(statistics: QueryStatistics, settings: ConditioningSettings) -> bool:
    """A query is conditioned when it is dark or noisy by the recipe's thresholds."""
    return (statistics.luminance <= settings.max_luminance
            or statistics.noise >= settings.min_noise)
