# The default offline recipe: the RLOCS pipeline with classical components, no learned
# weights. SIFT (RootSIFT) local features, mutual nearest neighbours with a ratio test,
# DenseVLAD retrieval with a codebook fitted on the mapping images, pycolmap LO-RANSAC PnP;
# FM-PnP per candidate + DBSCAN + re-ranking (Modules II-III), then iterative refinement
# with the geometric observation constraints (Module IV). A query that needs it escalates
# (docs/night.md): a dark or noisy one is extracted with SIFT tuned for night, one whose 3
# candidates give no verified pose gets 10, a weak candidate pose is grown by Module IV's guided
# matching, and one still without a pose is localized with ALIKED where its weights are
# installed; a clean query takes the plain path. See docs/recipes.md for every key.
name: default
description: Offline RLOCS (SIFT + MNN + DenseVLAD + LO-RANSAC), coarse stage + OC refinement.

local_feature:
  plugin: sift
  params:
    max_keypoints: 4096
    root_sift: true
    # Detected at 768 px on the longer side (OpenCV's SIFT doubles it for its first octave):
    # a fifth of full-size SIFT's time on Strecha's 1536 px, and fewer keypoints to match, at
    # the same recall and precision by day and at every night level, medians within a few
    # mm of 1024 px (docs/benchmarks.md, "Query profile"). Smaller images are
    # taken as they are.
    max_size: 768

matcher:
  plugin: mnn
  params:
    ratio_threshold: 0.8
    mutual: true

global_descriptor:
  plugin: densevlad
  params:
    clusters: 64

# Two-tier retrieval (docs/retrieval.md): a query is first retrieved by the VLAD of the
# RootSIFT it already has. Where two or more of those candidates agree on its pose
# (localization.first_tier), DenseVLAD's dense pass is never made for it; any other query,
# and every one conditioned as dark or noisy, is retrieved with DenseVLAD as before.
first_global_descriptor:
  plugin: vlad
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
  # A pose whose confidence is below this is held back (failure low_confidence, the pose kept
  # in the record under rejected_pose): chosen on the shipped confidence model's scene-out
  # precision-recall curve of SIFT's poses, the lowest bar whose poses are right within
  # (0.5 m, 5°) 99% of the time over 13 scenes of night, wide and fisheye lenses and low
  # resolution (0.657; docs/night.md, "Confidence"). The learned step has its own bar below.
  min_confidence: 0.66
  match_triangulated_only: true
  first_tier:
    min_agreeing_candidates: 2
    # The first tier matches the query once with the union of its candidates' 3D points, each
    # with the descriptor of the best-retrieved image that sees it, instead of once per image:
    # they share about half their points, so matching costs 35-45% less (docs/benchmarks.md,
    # "Query profile"). auto: union where the matcher matches descriptors alone,
    # as mnn does. A query the first tier leaves is matched per candidate, as the paper does:
    # under night the union's ratio test keeps fewer matches.
    candidate_matching: auto
    # The first tier matches the query's 2048 strongest keypoints (of up to 4,096): a day
    # query's pose needs no more, and where a query has many more (the synthetic street's
    # have up to 3,465) matching costs up to 45% less. A query the first tier leaves is
    # matched with all of them (docs/benchmarks.md, "Query profile").
    max_query_keypoints: 2048
  coarse:
    pose: per_candidate
    clustering: {method: dbscan, position_scale_m: 1.0, rotation_scale_deg: 10.0}
    rerank: true
  refinement:
    enabled: true
    max_iterations: 4
    point_descriptors: medoid
    search_radius_px: 16.0
    # A coarse pose whose Monte-Carlo spread is already this small is kept: an iteration
    # would move it by a millimetre or two either way, at the cost of a KNN, a PnP and
    # another Monte-Carlo run (docs/benchmarks.md, "Query profile"). Half the sub-poses are
    # solved first; where their spread is within half of both bounds, that settles it. No
    # measured pose so kept would have been iterated on all 24 (docs/architecture.md).
    certain: {position_m: 0.005, rotation_deg: 0.05, screen_share: 0.5, screen_margin: 0.5}
  escalation:
    conditioning:
      enabled: true
      max_luminance: 20.0
      min_noise: 4.5
      # Keyed by local feature plugin: a recipe whose local feature has no entry (the learned
      # ones) is never conditioned; the other steps do not depend on the feature.
      params:
        sift: {clahe: true, contrast_threshold: 0.02, max_keypoints: 8192}
    more_candidates: {enabled: true, top_k: 10}
    grow: {enabled: true, min_seed_inliers: 6, max_iterations: 3, max_position_m: 0.05,
           max_rotation_deg: 0.5}
    # The last step, with ALIKED's weights ($RLOCS_WEIGHTS or the torch hub cache, fetched
    # there on first use where a network is reachable, docs/learned-features.md): the map
    # holds an ALIKED part beside SIFT, and a query no SIFT step localized is localized again
    # on it. Where the weights are neither found nor fetched, the map is built without that
    # part and the step is skipped, with a warning.
    learned:
      enabled: true
      local_feature:
        plugin: aliked
        params: {weights: aliked-n16.pth, max_size: 1024, max_keypoints: 4096}
      matcher:
        plugin: mnn
        params: {ratio_threshold: 0.8, mutual: true}
      # The step's own bar, from the scene-out curve of its poses alone (0.201): ALIKED's
      # right poses score lower than SIFT's (the pavilion's night-006, 1.2 cm off, scores
      # 0.62), its one wrong pose of 43 scored 0.19.
      min_confidence: 0.2

observation_filters:
  - plugin: visibility_cone
  - plugin: reprojection

evaluation:
  thresholds: [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]

execution:
  # Two queries (and two mapping images) at a time: each thread has its own plugins, so the
  # poses are those of one worker, and one query's Python-bound matching and PnP overlap the
  # other's extraction. On the 2-core machine a session's wall clock per query drops by a
  # quarter to a third (docs/benchmarks.md, "Query sessions"); set it to your core count.
  workers: 2
