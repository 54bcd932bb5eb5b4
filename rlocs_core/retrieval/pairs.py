"""Image retrieval by global descriptors, and the choice of mapping pairs."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rlocs_core.config.settings import SearchSettings
from rlocs_core.errors import PluginError
from rlocs_core.geometry import MIN_BASELINE_M, Pose
from rlocs_core.retrieval.search import SearchIndex


def top_k(queries: np.ndarray, database: np.ndarray, k: int,
          settings: SearchSettings | None = None) -> np.ndarray:
    """(Q, min(k, N)) database indices by decreasing inner product (cosine similarity of
    unit vectors); ties by database order, reproducibly (``rlocs_core.retrieval.search``)."""
    return SearchIndex(database, settings).search(queries, k)[1]


def retrieval_pairs(descriptors: np.ndarray, k: int,
                    settings: SearchSettings | None = None) -> list[tuple[int, int]]:
    """Each image with its k most similar others; pairs (i, j), i < j, without repeats."""
    if len(descriptors) < 2:
        return []
    index = SearchIndex(descriptors, settings)
    k = min(k, len(descriptors) - 1)
    _, neighbours = index.search(descriptors, k + 1)  # one more: the image itself
    pairs = set()
    for i, row in enumerate(neighbours):
        others = [int(j) for j in row if j != i and j >= 0][:k]
        pairs.update((min(i, j), max(i, j)) for j in others)
    return sorted(pairs)


def ordered_descriptors(described: Mapping[str, np.ndarray], names: list[str],
                        plugin: str) -> np.ndarray:
    """(N, D) float32 rows of ``described`` in the order of ``names``; every name needed."""
    missing = [name for name in names if name not in described]
    if missing:
        raise PluginError(
            f"global_descriptor {plugin}: fit_describe returned no descriptor for "
            f"{len(missing)} of {len(names)} mapping images (e.g. {missing[0]}); it must "
            "describe every image it is given"
        )
    return np.stack([np.asarray(described[name], np.float32) for name in names])


def pose_proximity_pairs(
    poses: list[Pose], k: int, max_angle_deg: float = 90.0
) -> list[tuple[int, int]]:
    """Each image with its k nearest camera centres among those viewing a similar direction
    and at least ``MIN_BASELINE_M`` away: cameras sharing a centre are the nearest of all,
    yet give nothing to verify or triangulate."""
    centers = np.stack([pose.center for pose in poses])
    axes = np.stack([pose.rotation[2] for pose in poses])  # viewing direction in world frame
    distance = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    facing = axes @ axes.T >= np.cos(np.radians(max_angle_deg))
    distance[~facing | (distance < MIN_BASELINE_M)] = np.inf  # the diagonal too
    pairs = set()
    for i, row in enumerate(np.argsort(distance, axis=1, kind="stable")[:, :k]):
        pairs.update((min(i, int(j)), max(i, int(j))) for j in row if np.isfinite(distance[i, j]))
    return sorted(pairs)
