"""Module III: DBSCAN over the candidate poses, the winning cluster, the re-ranked list.

A wrong retrieval gives a pose far from the others; clustering keeps it from dragging the
final estimate, which pools only the winning cluster's correspondences.
"""

from __future__ import annotations

import numpy as np

from rlocs_core.config.settings import ClusteringSettings
from rlocs_core.geometry import Pose, rotation_error_deg
from rlocs_core.localization.records import Candidate


def pose_distances(poses: list[Pose], position_scale_m: float,
                   rotation_scale_deg: float) -> np.ndarray:
    """Pairwise sqrt((Δposition / scale)² + (Δrotation / scale)²), dimensionless."""
    centers = np.stack([p.center for p in poses])
    position = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    rotation = np.array([[rotation_error_deg(a, b) for b in poses] for a in poses])
    return np.hypot(position / position_scale_m, rotation / rotation_scale_deg)


def cluster_candidates(candidates: list[Candidate], settings: ClusteringSettings) -> int | None:
    """Set each verified candidate's ``cluster``; return the winning cluster's id.

    The winner holds the most inliers in all; a tie goes to the cluster with the
    best-ranked candidate. None when no candidate is verified or DBSCAN calls every
    pose noise. With ``method: none`` all verified candidates form cluster 0.
    """
    verified = [c for c in candidates if c.verified]
    if not verified:
        return None
    if settings.method == "none":
        labels = np.zeros(len(verified), np.int64)
    else:
        # scikit-learn takes a second to import: not for the CLI's commands that only check
        from sklearn.cluster import DBSCAN

        distances = pose_distances([c.fit.cam_from_world for c in verified],
                                   settings.position_scale_m, settings.rotation_scale_deg)
        labels = DBSCAN(eps=settings.eps, min_samples=settings.min_samples,
                        metric="precomputed").fit_predict(
            distances, sample_weight=[c.num_inliers for c in verified])
    for candidate, label in zip(verified, labels, strict=True):
        candidate.cluster = int(label)
    clusters = sorted(set(labels.tolist()) - {-1})
    if not clusters:
        return None

    def strength(label: int) -> tuple[int, int]:
        members = [c for c in verified if c.cluster == label]
        return sum(c.num_inliers for c in members), -min(c.rank for c in members)

    return max(clusters, key=strength)


def rerank(candidates: list[Candidate]) -> list[Candidate]:
    """Spatial-verification re-ranking (as in DELG): verified candidates by inliers, most
    first (ties by retrieval rank), then the unverified ones in retrieval order."""
    verified = sorted((c for c in candidates if c.verified), key=lambda c: (-c.num_inliers, c.rank))
    return verified + [c for c in candidates if not c.verified]
