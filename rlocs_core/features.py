"""Plain data exchanged between stages: local features, matches, pose estimates."""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from rlocs_core.geometry import Pose


class DescriptorMetric(StrEnum):
    """How descriptors are compared. ``l2`` covers unit-norm descriptors compared by dot product."""

    L2 = "l2"


@dataclass(frozen=True)
class Features:
    """Local features of one image.

    keypoints: (N, 2) float32 pixels, COLMAP convention; scores: (N,) float32;
    descriptors: (N, D) float32; image_size: (width, height) in pixels of the image the
    keypoints lie in, for matchers that read geometry (LightGlue normalises keypoints by it).
    None where the plugin does not say: the core fills it from the image or its camera.
    """

    keypoints: np.ndarray
    scores: np.ndarray
    descriptors: np.ndarray
    metric: DescriptorMetric = DescriptorMetric.L2
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        n = len(self.keypoints)
        if self.keypoints.shape != (n, 2) or self.scores.shape != (n,):
            raise ValueError(
                f"keypoints must be (N,2) and scores (N,), got {self.keypoints.shape} "
                f"and {self.scores.shape}"
            )
        if self.descriptors.ndim != 2 or len(self.descriptors) != n:
            raise ValueError(f"descriptors must be (N,D) with N={n}, got {self.descriptors.shape}")

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def dimension(self) -> int:
        return int(self.descriptors.shape[1])

    def subset(self, indices: np.ndarray) -> Features:
        return Features(self.keypoints[indices], self.scores[indices], self.descriptors[indices],
                        self.metric, self.image_size)

    def with_image_size(self, width: int, height: int) -> Features:
        """These features with ``image_size`` (width, height) where the plugin left it None."""
        if self.image_size is not None:
            return self
        return replace(self, image_size=(int(width), int(height)))


@dataclass(frozen=True)
class Matches:
    """Correspondences between two feature sets: index pairs (M, 2) int64 and scores (M,)."""

    indices: np.ndarray
    scores: np.ndarray

    def __post_init__(self) -> None:
        m = len(self.indices)
        if self.indices.shape != (m, 2) or self.scores.shape != (m,):
            raise ValueError(
                f"indices must be (M,2) and scores (M,), got {self.indices.shape} "
                f"and {self.scores.shape}"
            )

    def __len__(self) -> int:
        return len(self.indices)

    @classmethod
    def empty(cls) -> Matches:
        return cls(np.zeros((0, 2), np.int64), np.zeros((0,), np.float32))


@dataclass(frozen=True)
class PoseEstimate:
    """A solver's answer: the pose and which of the given 2D-3D matches support it."""

    cam_from_world: Pose
    inlier_mask: np.ndarray

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier_mask))
