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
    length the pose solver estimates (a query without intrinsics). ``near_images``: the
    indices of the map images a position prior leaves to retrieval; None: every image.
    """

    name: str
    features: Features
    camera: Camera
    keypoint_labels: np.ndarray | None = None
    estimate_focal: bool = False
    near_images: np.ndarray | None = None

    def with_camera(self, camera: Camera | None) -> Query:
        """The query seen through an estimated camera (a fit's); itself where None."""
        return self if camera is None else replace(self, camera=camera)

    def strongest(self, count: int | None) -> Query:
        """The query with only its ``count`` highest-scoring keypoints (ties: the first), in
        their order; itself where it has no more (or ``count`` is None)."""
        if count is None or len(self.features) <= count:
            return self
        keep = np.sort(np.argsort(-self.features.scores, kind="stable")[:count])
        labels = None if self.keypoint_labels is None else self.keypoint_labels[keep]
        return replace(self, features=self.features.subset(keep), keypoint_labels=labels)

    def points2d(self, keypoint_indices: np.ndarray) -> np.ndarray:
        return self.features.keypoints[keypoint_indices].astype(np.float64)

