"""The plain data that the localization steps hand to each other and to ``queries.json``."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.intrinsics import GIVEN, QueryIntrinsics
from rlocs_core.localization.covariance import PoseCovariance
from rlocs_core.localization.prior import PriorUse


class Failure(StrEnum):
    """Why a query is not localized (``failure`` in ``queries.json`` and in the service's
    answers, written as the value): ``no_matches``, no candidate gave a 2D-3D match (an
    image without keypoints neither); ``no_candidate_pose``, FM-PnP verified no candidate;
    ``all_candidates_noise``, DBSCAN clustered none; ``no_pose``, the final PnP failed;
    ``too_few_inliers``, the pose has fewer than ``min_inliers``; ``low_confidence``, its
    confidence is below ``localization.min_confidence`` (the record keeps the pose as
    ``rejected_pose``); ``ambiguous``, the escalation's grow step found two seeds that
    converge apart (``escalation.grow.rival_seeds``)."""

    NO_MATCHES = "no_matches"
    NO_CANDIDATE_POSE = "no_candidate_pose"
    ALL_CANDIDATES_NOISE = "all_candidates_noise"
    NO_POSE = "no_pose"
    TOO_FEW_INLIERS = "too_few_inliers"
    LOW_CONFIDENCE = "low_confidence"
    AMBIGUOUS = "ambiguous"


@dataclass(frozen=True, eq=False)
class Correspondences:
    """2D-3D matches: query keypoint ``keypoints[i]`` sees map point ``points[i]``."""

    keypoints: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.keypoints)

    @classmethod
    def empty(cls) -> Correspondences:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64))

    def subset(self, mask_or_indices: np.ndarray) -> Correspondences:
        return Correspondences(self.keypoints[mask_or_indices], self.points[mask_or_indices])

    @classmethod
    def pooled(cls, parts: list[Correspondences]) -> Correspondences:
        """The union of several sets; a (keypoint, point) pair found twice counts once."""
        if not parts:
            return cls.empty()
        pairs = np.stack([np.concatenate([p.keypoints for p in parts]),
                          np.concatenate([p.points for p in parts])], axis=1)
        pairs = np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)
        return cls(pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64))


@dataclass(eq=False)
class PoseFit:
    """A PoseSolver's answer on given correspondences, kept with them; ``camera``: the
    intrinsics estimated with the pose, None where they were given."""

    cam_from_world: Pose
    correspondences: Correspondences
    inlier_mask: np.ndarray
    camera: Camera | None = None

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inlier_mask))

    @property
    def inliers(self) -> Correspondences:
        return self.correspondences.subset(self.inlier_mask)


@dataclass(frozen=True, eq=False)
class Inliers:
    """The returned pose's inliers: query pixels (N, 2), COLMAP convention, and the ids of
    the map points (N,) they see (rows of the map's points3d)."""

    pixels: np.ndarray
    point_ids: np.ndarray

    def to_json(self) -> dict[str, Any]:
        # Hundredths of a pixel: keypoints are no more precise, and queries.json stays small.
        return {"pixels": np.round(self.pixels, 2).tolist(),
                "point_ids": self.point_ids.astype(int).tolist()}


@dataclass(eq=False)
class Candidate:
    """One retrieved map image and what FM-PnP made of it (Module III)."""

    name: str
    rank: int
    similarity: float
    num_matches: int = 0
    #: matches the pose-free filters rejected (written as num_semantic_rejected, the
    #: key's first name, which readers of queries.json keep: docs/data-formats.md)
    num_rejected_by_filters: int = 0
    correspondences: Correspondences = field(default_factory=Correspondences.empty)
    fit: PoseFit | None = None
    verified: bool = False
    cluster: int = -1  # -1: in no cluster (noise, unverified, or clustering off)
    #: the candidates matched together with this one (``CandidateMatcher``), itself included
    match_group: tuple[str, ...] = ()

    @property
    def num_inliers(self) -> int:
        return self.fit.num_inliers if self.fit is not None else 0

    def to_json(self) -> dict[str, Any]:
        pose = self.fit.cam_from_world if self.fit is not None else None
        return {
            "name": self.name,
            "rank": self.rank,
            "similarity": self.similarity,
            "num_matches": self.num_matches,
            "num_semantic_rejected": self.num_rejected_by_filters,
            "num_correspondences": len(self.correspondences),
            "num_inliers": self.num_inliers,
            "verified": self.verified,
            "cluster": self.cluster,
            **pose_json(pose),
        }


@dataclass(frozen=True)
class Uncertainty:
    """Monte-Carlo spread of sub-poses around a pose (Module IV's convergence measure)."""

    position_m: float
    rotation_deg: float
    score: float  # position / scale + rotation / scale: what must shrink
    num_subposes: int

    def to_json(self) -> dict[str, Any]:
        finite = np.isfinite(self.score)
        return {
            "position_m": self.position_m if finite else None,
            "rotation_deg": self.rotation_deg if finite else None,
            "score": self.score if finite else None,
            "num_subposes": self.num_subposes,
        }


@dataclass
class Iteration:
    """One pass of Module IV."""

    index: int
    num_points_selected: int
    num_matches: int
    num_after_filters: int  # the matches every filter kept
    num_inliers: int
    uncertainty: Uncertainty | None
    accepted: bool
    seconds: float

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "num_points_selected": self.num_points_selected,
            "num_matches": self.num_matches,
            "num_after_filters": self.num_after_filters,
            "num_inliers": self.num_inliers,
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_json(),
            "accepted": self.accepted,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class RigRecord:
    """What a rig frame did for one camera's image (``localization/rig.py``), as
    ``queries.json`` records it."""

    rig: str
    cameras: int
    path: str
    joint_inliers: int
    own_inliers: int
    rig_from_world: Pose | None

    def to_json(self) -> dict[str, Any]:
        return {"rig": self.rig, "cameras": self.cameras, "path": self.path,
                "joint_inliers": self.joint_inliers, "own_inliers": self.own_inliers,
                "rig_from_world": pose_json(self.rig_from_world)}


@dataclass(eq=False)
class QueryResult:
    """The answer for one query, with what a user needs to understand it.

    ``failure`` says why a query is not localized (:class:`Failure`); None when it is.
    ``escalation`` names the escalation steps the query took (``localization.escalation``:
    ``conditioned``, ``more_candidates``, ``grown``), empty for the plain path.
    ``confidence``: the calibrated probability that the returned pose is right
    (:mod:`rlocs_core.localization.confidence`); None when not localized or without a spread.
    ``intrinsics``: the camera the query was localized with and where it came from, and
    ``estimated_camera`` the intrinsics estimated with the pose (a query without them).
    ``covariance``: the pose's uncertainty from the geometry of its inliers
    (:mod:`rlocs_core.localization.covariance`). ``rejected_pose``: a pose held back for
    ``low_confidence``, kept for inspection (``cam_from_world`` is then None).
    ``sequence``: the path a frame of a sequence took (``localization.sequence``):
    ``tracked`` from its predecessors' prediction, ``full`` localization, or ``lost`` (tracked,
    failed, then localized in full); None outside a sequence. ``prior``: the query's
    position prior and what it left to retrieval (``localization.prior``); None without one.
    ``rig``: how the image's rig frame was localized (``localization.rig``); None outside one.
    """

    name: str
    cam_from_world: Pose | None
    failure: Failure | None = None
    candidates: list[Candidate] = field(default_factory=list)
    reranked: list[str] = field(default_factory=list)
    winning_cluster: int | None = None
    num_correspondences: int = 0
    num_inliers: int = 0
    coarse_cam_from_world: Pose | None = None
    refinement: list[Iteration] = field(default_factory=list)
    coarse_uncertainty: Uncertainty | None = None
    uncertainty: Uncertainty | None = None
    inliers: Inliers | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    escalation: list[str] = field(default_factory=list)  # the steps taken, in order
    confidence: float | None = None
    intrinsics: QueryIntrinsics | None = None
    estimated_camera: Camera | None = None
    covariance: PoseCovariance | None = None
    rejected_pose: Pose | None = None
    sequence: str | None = None
    prior: PriorUse | None = None
    rig: RigRecord | None = None

    @property
    def localized(self) -> bool:
        return self.cam_from_world is not None

    @property
    def retrieved(self) -> list[str]:
        return [c.name for c in self.candidates]

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "localized": self.localized,
            "failure": None if self.failure is None else self.failure.value,
            **pose_json(self.cam_from_world),
            "retrieved": self.retrieved,
            "reranked": self.reranked,
            "matches_per_candidate": {c.name: c.num_matches for c in self.candidates},
            "candidates": [c.to_json() for c in self.candidates],
            "winning_cluster": self.winning_cluster,
            "num_correspondences": self.num_correspondences,
            "num_inliers": self.num_inliers,
            "coarse": pose_json(self.coarse_cam_from_world),
            "refinement": [i.to_json() for i in self.refinement],
            "coarse_uncertainty": _optional_json(self.coarse_uncertainty),
            "uncertainty": _optional_json(self.uncertainty),
            "inliers": _optional_json(self.inliers),
            "seconds": self.seconds,
            "escalation": self.escalation,
            "confidence": self.confidence,
            "covariance": _optional_json(self.covariance),
            "rejected_pose": (None if self.rejected_pose is None
                              else pose_json(self.rejected_pose)),
            "sequence": self.sequence,
            "prior": _optional_json(self.prior),
            "rig": None if self.rig is None else self.rig.to_json(),
            # null where the camera was given for the image's size and used as it is
            "intrinsics": (None if self.intrinsics is None or self.intrinsics.source == GIVEN
                           else self.intrinsics.to_json(self.estimated_camera)),
        }


def pose_json(pose: Pose | None) -> dict[str, Any]:
    """A pose as JSON fields: quaternion (w, x, y, z), translation, camera centre."""
    if pose is None:
        return {"qvec_wxyz": None, "tvec": None, "center": None}
    return {"qvec_wxyz": pose.quaternion.tolist(), "tvec": pose.translation.tolist(),
            "center": pose.center.tolist()}


def _optional_json(value: Uncertainty | Inliers | PoseCovariance | PriorUse | None
                   ) -> dict[str, Any] | None:
    return None if value is None else value.to_json()
