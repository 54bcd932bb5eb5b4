# R2D2 local features (naver's r2d2_WASF_N16.pt, CC BY-NC-SA 3.0) instead of SIFT; the rest
# is the default recipe. `weights` is a bare file name, searched in $RLOCS_WEIGHTS, then in the
# torch hub cache (docs/learned-features.md); `download: true` fetches it when online.
extends: default.yaml
name: r2d2
description: Default recipe with R2D2 (WASF N16) multi-scale local features.
# The first tier is measured for SIFT only, where conditioning keeps night queries from it
# (docs/retrieval.md, "Two-tier retrieval"); this feature is never conditioned.
first_global_descriptor: null
local_feature:
  plugin: r2d2
  params:
    weights: r2d2_WASF_N16.pt
    max_size: 1024
    top_k: 5000
# The default's learned last step (ALIKED on a query SIFT could not localize) is off: this
# recipe measures its own local feature alone (docs/night.md).
localization:
  # The shipped confidence model was fitted on SIFT's poses (default.yaml): a learned
  # feature's inliers and noise are other, so its poses are not held back by that model's bar.
  min_confidence: null
  escalation:
    learned: {enabled: false}
