"""The query as the localization steps see it: features, camera and keypoint labels."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rlocs_core.features import Features
from rlocs_core.geometry import Camera


@dataclass(frozen=True, eq=False)
class Query:
    """One query image reduced to what matching and pose solving need.

    ``keypoint_labels`` (N,) are the Segmenter's labels under each keypoint, or None when
    the recipe has no Segmenter. ``estimate_focal``: the camera is a prior whose focal
    length the pose solver estimates (a query without intrinsics).
    """

    name: str
    features: Features
    camera: Camera
    keypoint_labels: np.ndarray | None = None
    estimate_focal: bool = False

    def with_camera(self, camera: Camera | None) -> Query:
        """The query seen through an estimated camera (a fit's); itself where None."""
        return self if camera is None else replace(self, camera=camera)

    def points2d(self, keypoint_indices: np.ndarray) -> np.ndarray:
        return self.features.keypoints[keypoint_indices].astype(np.float64)

