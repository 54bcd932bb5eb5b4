"""Absolute pose with pycolmap: LO-RANSAC (P3P) and non-linear refinement on the inliers."""

from __future__ import annotations

import numpy as np
import pycolmap
from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.features import PoseEstimate
from rlocs_core.geometry import Camera, Pose
from rlocs_core.interfaces import PoseSolver

MIN_CORRESPONDENCES = 4


class PycolmapPnPParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_error_px: float = Field(8.0, gt=0.0, description="RANSAC inlier threshold")
    min_inlier_ratio: float = Field(0.01, gt=0.0, le=1.0)
    confidence: float = Field(0.99999, gt=0.0, lt=1.0)
    max_iterations: int = Field(10000, ge=1)
    seed: int = Field(0, description="RANSAC random seed, for reproducible poses")


class PycolmapPoseSolver(PoseSolver):
    """``pycolmap.estimate_and_refine_absolute_pose``, camera intrinsics fixed."""

    name = "pycolmap_lo_ransac"
    Params = PycolmapPnPParams

    def solve(
        self, points2d: np.ndarray, points3d: np.ndarray, camera: Camera
    ) -> PoseEstimate | None:
        if len(points2d) < MIN_CORRESPONDENCES:
            return None
        options = pycolmap.AbsolutePoseEstimationOptions()
        options.ransac.max_error = self.params.max_error_px
        options.ransac.min_inlier_ratio = self.params.min_inlier_ratio
        options.ransac.confidence = self.params.confidence
        options.ransac.max_num_trials = self.params.max_iterations
        options.ransac.random_seed = self.params.seed
        answer = pycolmap.estimate_and_refine_absolute_pose(
            np.asarray(points2d, np.float64), np.asarray(points3d, np.float64),
            camera.to_pycolmap(), options,
        )
        if answer is None:
            return None
        return PoseEstimate(Pose.from_pycolmap(answer["cam_from_world"]),
                            np.asarray(answer["inlier_mask"], dtype=bool))

    def refine(
        self, points2d: np.ndarray, points3d: np.ndarray, camera: Camera, initial: Pose
    ) -> Pose | None:
        if len(points2d) < MIN_CORRESPONDENCES:
            return None
        answer = pycolmap.refine_absolute_pose(
            initial.to_pycolmap(), np.asarray(points2d, np.float64),
            np.asarray(points3d, np.float64), np.ones(len(points2d), bool),
            camera.to_pycolmap(),
        )
        return None if answer is None else Pose.from_pycolmap(answer["cam_from_world"])
