# The default offline recipe: the RLOCS pipeline with classical components, no learned
# weights. SIFT (RootSIFT) local features, mutual nearest neighbours with a ratio test,
# DenseVLAD retrieval with a codebook fitted on the mapping images, pycolmap LO-RANSAC PnP;
# FM-PnP per candidate + DBSCAN + re-ranking (Modules II-III), then iterative refinement
# with the geometric observation constraints (Module IV). See docs/recipes.md for every key.
name: default
description: Offline RLOCS (SIFT + MNN + DenseVLAD + LO-RANSAC), coarse stage + OC refinement.

local_feature:
  plugin: sift
  params:
    max_keypoints: 4096
    root_sift: true

matcher:
  plugin: mnn
  params:
    ratio_threshold: 0.8
    mutual: true

global_descriptor:
  plugin: densevlad
  params:
    clusters: 64

pose_solver:
  plugin: pycolmap_lo_ransac
  params:
    max_error_px: 8.0

mapping:
  pairs:
    method: retrieval
    top_k: 5
  max_epipolar_error_px: 4.0
  max_reprojection_error_px: 4.0
  min_triangulation_angle_deg: 1.5

localization:
  retrieval_top_k: 3
  min_inliers: 12
  match_triangulated_only: true
  coarse:
    pose: per_candidate
    clustering: {method: dbscan, position_scale_m: 1.0, rotation_scale_deg: 10.0}
    rerank: true
  refinement:
    enabled: true
    max_iterations: 4
    point_descriptors: medoid
    search_radius_px: 16.0

observation_filters:
  - plugin: visibility_cone
  - plugin: reprojection

evaluation:
  thresholds: [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]

execution:
  workers: 1
