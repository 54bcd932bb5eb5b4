"""Monte-Carlo pose uncertainty (paper Sec. III-C): PnP on random subsets of the matches,
and the spread of those sub-poses around the current pose."""

from __future__ import annotations

import numpy as np

from rlocs_core.config.settings import RefinementSettings
from rlocs_core.geometry import position_error, rotation_error_deg
from rlocs_core.interfaces import PoseSolver
from rlocs_core.localization.candidates import finite_pose
from rlocs_core.localization.query import Query
from rlocs_core.localization.records import PoseFit, Uncertainty
from rlocs_core.maps.scene_map import SceneMap

MIN_SUBSET = 6


def pose_uncertainty(fit: PoseFit, query: Query, solver: PoseSolver, scene_map: SceneMap,
                     settings: RefinementSettings, rng: np.random.Generator) -> Uncertainty:
    """Median position and rotation deviation of the sub-poses from ``fit``'s pose.

    Subsets are drawn from the fit's inliers: the outliers are what RANSAC already
    rejected, and the spread should measure how well the supporting matches pin the pose.
    So each sub-pose is the solver's least-squares ``refine`` from the current pose, with no
    RANSAC: 24 sub-poses then cost milliseconds, not a RANSAC run each; the solver's
    ``refine_many`` may spread them over threads. The subsets are drawn in the same order
    either way, so the spread does not depend on it.
    """
    inliers = fit.inliers
    sizes = [round(fraction * len(inliers)) for fraction in settings.subset_fractions]
    subsets = [rng.choice(len(inliers), size, replace=False) for size in sizes
               if size >= MIN_SUBSET for _ in range(settings.samples_per_fraction)]
    refined = solver.refine_many(query.points2d(inliers.keypoints),
                                 scene_map.points3d[inliers.points], query.camera,
                                 fit.cam_from_world, subsets)
    positions, rotations = [], []
    for sub in refined:
        sub = finite_pose(sub, solver)
        if sub is None:
            continue
        positions.append(position_error(sub, fit.cam_from_world))
        rotations.append(rotation_error_deg(sub, fit.cam_from_world))
    if not positions:
        return Uncertainty(float("inf"), float("inf"), float("inf"), 0)
    # The median deviation, not the RMS: a sub-PnP on a few matches now and then lands on
    # a degenerate pose, and one such outlier would decide the comparison alone.
    position = float(np.median(positions))
    rotation = float(np.median(rotations))
    score = position / settings.position_scale_m + rotation / settings.rotation_scale_deg
    return Uncertainty(position, rotation, score, len(positions))
