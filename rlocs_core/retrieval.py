"""Image retrieval by global descriptors, and the choice of mapping pairs."""

from __future__ import annotations

import numpy as np

from rlocs_core.geometry import Pose


def top_k(queries: np.ndarray, database: np.ndarray, k: int) -> np.ndarray:
    """(Q, min(k, N)) database indices by decreasing cosine similarity."""
    similarity = np.atleast_2d(queries) @ database.T
    k = min(k, database.shape[0])
    # Stable sort on -similarity: ties are broken by database order, reproducibly.
    return np.argsort(-similarity, axis=1, kind="stable")[:, :k]


def retrieval_pairs(descriptors: np.ndarray, k: int) -> list[tuple[int, int]]:
    """Each image with its k most similar others; pairs (i, j), i < j, without repeats."""
    similarity = descriptors @ descriptors.T
    np.fill_diagonal(similarity, -np.inf)
    neighbours = np.argsort(-similarity, axis=1, kind="stable")[:, : min(k, len(descriptors) - 1)]
    return sorted({(min(i, j), max(i, j)) for i, row in enumerate(neighbours) for j in row})


def pose_proximity_pairs(
    poses: list[Pose], k: int, max_angle_deg: float = 90.0
) -> list[tuple[int, int]]:
    """Each image with its k nearest camera centres among those viewing a similar direction."""
    centers = np.stack([pose.center for pose in poses])
    axes = np.stack([pose.rotation[2] for pose in poses])  # viewing direction in world frame
    distance = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    facing = axes @ axes.T >= np.cos(np.radians(max_angle_deg))
    distance[~facing] = np.inf
    np.fill_diagonal(distance, np.inf)
    pairs = set()
    for i, row in enumerate(np.argsort(distance, axis=1, kind="stable")[:, :k]):
        pairs.update((min(i, int(j)), max(i, int(j))) for j in row if np.isfinite(distance[i, j]))
    return sorted(pairs)
