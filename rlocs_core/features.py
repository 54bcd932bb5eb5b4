"""Plain data exchanged between stages: local features, matches, pose estimates."""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from rlocs_core.geometry import Camera, Pose

if TYPE_CHECKING:
    import torch


class DescriptorMetric(StrEnum):
    """How descriptors are compared. ``l2`` covers unit-norm descriptors compared by dot product."""

    L2 = "l2"


@dataclass(frozen=True, eq=False)
class Features:
    """Local features of one image.

    keypoints: (N, 2) float32 pixels, COLMAP convention; scores: (N,) float32;
    descriptors: (N, D) float32; image_size: (width, height) in pixels of the image the
    keypoints lie in, for matchers that read geometry (LightGlue normalises keypoints by it).
    None where the plugin does not say: the core fills it from the image or its camera.

    Features made of several parts (the ``hybrid`` of two local features) say which part
    each keypoint belongs to: ``part`` (N,) integers in [0, K) and ``part_widths`` the K
    parts' descriptor sizes. Part k's descriptors occupy columns
    ``sum(part_widths[:k]) : sum(part_widths[:k + 1])`` and every other column of its rows
    is zero, so each row keeps its part's norm. Keypoints of different parts are never to
    be matched: every stage that compares descriptors compares within a part. Both are
    None for ordinary features.
    """

    keypoints: np.ndarray
    scores: np.ndarray
    descriptors: np.ndarray
    metric: DescriptorMetric = DescriptorMetric.L2
    image_size: tuple[int, int] | None = None
    part: np.ndarray | None = None
    part_widths: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.keypoints)
        if self.keypoints.shape != (n, 2) or self.scores.shape != (n,):
            raise ValueError(
                f"keypoints must be (N,2) and scores (N,), got {self.keypoints.shape} "
                f"and {self.scores.shape}"
            )
        if self.descriptors.ndim != 2 or len(self.descriptors) != n:
            raise ValueError(f"descriptors must be (N,D) with N={n}, got {self.descriptors.shape}")
        if (self.part is None) != (self.part_widths is None):
            raise ValueError("part and part_widths go together: give both or neither")
        if self.part is not None:
            self._check_parts()

    def _check_parts(self) -> None:
        widths = self.part_widths
        if self.part.shape != (len(self),) or self.part.dtype.kind not in "iu":
            raise ValueError(f"part must be (N,) integers with N={len(self)}, got "
                             f"{self.part.dtype} {self.part.shape}")
        if sum(widths) != self.dimension or min(widths, default=0) < 1:
            raise ValueError(f"part_widths {widths} must be positive and add up to the "
                             f"descriptor size {self.dimension}")
        if len(self) and not 0 <= self.part.min() <= self.part.max() < len(widths):
            raise ValueError(f"part ids must lie in [0, {len(widths)}), got "
                             f"[{self.part.min()}, {self.part.max()}]")

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def dimension(self) -> int:
        return int(self.descriptors.shape[1])

    def subset(self, indices: np.ndarray) -> Features:
        return Features(self.keypoints[indices], self.scores[indices], self.descriptors[indices],
                        self.metric, self.image_size,
                        None if self.part is None else self.part[indices], self.part_widths)

    def with_image_size(self, width: int, height: int) -> Features:
        """These features with ``image_size`` (width, height) where the plugin left it None."""
        if self.image_size is not None:
            return self
        return replace(self, image_size=(int(width), int(height)))


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """A solver's answer: the pose and which of the given 2D-3D matches support it;
    ``camera``: the intrinsics estimated with the pose (``PoseSolver.solve_focal``), None
    where the camera was held fixed."""

    cam_from_world: Pose
    inlier_mask: np.ndarray
    camera: Camera | None = None

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier_mask))


def nearest_l2(queries: np.ndarray, candidates: np.ndarray, k: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest candidates of each query descriptor by L2 distance: distances
    (N, k) float32, nearest first, and candidate indices (N, k) int64; ``k`` is at most
    ``len(candidates)``.

    Descriptors are compared in float32 on torch (one multi-threaded matrix product); the
    matchers and direct 2D-3D matching share this one search.
    """
    q, c = _descriptor_tensor(queries), _descriptor_tensor(candidates)
    best, nearest = _l2_ranking(q, c).topk(k, dim=1)
    distances = ((q * q).sum(1)[:, None] - best).clamp(min=0.0).sqrt()
    return distances.numpy(), nearest.numpy()


def nearest_l2_index(queries: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """The index (N,) of each query's nearest candidate by L2 distance (the first of equals)."""
    return _l2_ranking(_descriptor_tensor(queries), _descriptor_tensor(candidates)).argmax(
        dim=1).numpy()


def _descriptor_tensor(descriptors: np.ndarray) -> torch.Tensor:
    import torch  # here, not at the top: the registry imports this module without torch

    return torch.from_numpy(np.ascontiguousarray(descriptors, dtype=np.float32))


def _l2_ranking(queries: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """(N, M) scores that order the candidates of each query as their L2 distance does."""
    import torch

    # |q-c|² = |q|² + |c|² - 2qc. Per row |q|² is constant, so rank by 2qc - |c|²: one
    # matrix product and no full-size temporaries.
    return torch.addmm(-(candidates * candidates).sum(1)[None], queries, candidates.T,
                       alpha=2.0)
