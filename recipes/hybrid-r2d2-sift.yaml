# Hybrid local features (the paper's Module I combines SuperPoint and R2D2; no SuperPoint
# weights can be had offline, so SIFT stands in): R2D2 as in recipes/r2d2.yaml and SIFT as in
# the default recipe on every image, each matched by its own mutual-NN matcher, their 2D-3D
# correspondences pooled for PnP. The rest is the default recipe.
extends: default.yaml
name: hybrid-r2d2-sift
description: Default recipe with hybrid R2D2 + SIFT local features, pooled for PnP.
# The first tier is measured for SIFT only, where conditioning keeps night queries from it
# (docs/retrieval.md, "Two-tier retrieval"); this feature is never conditioned.
first_global_descriptor: null
local_feature:
  plugin: hybrid
  params:
    features:
      - plugin: r2d2
        params:
          weights: r2d2_WASF_N16.pt
          max_size: 1024
          top_k: 5000
      - plugin: sift
        params:
          max_keypoints: 4096
          root_sift: true
matcher:
  plugin: hybrid
  params:
    matchers:
      - plugin: mnn
        params:
          ratio_threshold: 0.8
          mutual: true
      - plugin: mnn
        params:
          ratio_threshold: 0.8
          mutual: true
# The default's learned last step (ALIKED on a query SIFT could not localize) is off: this
# recipe measures its own local feature alone (docs/night.md).
localization:
  # The shipped confidence model was fitted on SIFT's poses (default.yaml): a learned
  # feature's inliers and noise are other, so its poses are not held back by that model's bar.
  min_confidence: null
  escalation:
    learned: {enabled: false}
