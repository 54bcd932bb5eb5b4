# ALIKED-n16 local features (Shiaoming/ALIKED, BSD-3-Clause) through kornia instead of SIFT;
# the rest is the default recipe. `weights` is a bare file name, searched in $RLOCS_WEIGHTS,
# then in the torch hub cache (docs/learned-features.md).
extends: default.yaml
name: aliked
description: Default recipe with ALIKED-n16 local features.
# The first tier is measured for SIFT only, where conditioning keeps night queries from it
# (docs/retrieval.md, "Two-tier retrieval"); this feature is never conditioned.
first_global_descriptor: null
local_feature:
  plugin: aliked
  params:
    weights: aliked-n16.pth
    max_size: 1024
    max_keypoints: 4096
# The default's learned last step (ALIKED on a query SIFT could not localize) is off: this
# recipe measures its own local feature alone (docs/night.md).
localization:
  # The shipped confidence model was fitted on SIFT's poses (default.yaml): a learned
  # feature's inliers and noise are other, so its poses are not held back by that model's bar.
  min_confidence: null
  escalation:
    learned: {enabled: false}
