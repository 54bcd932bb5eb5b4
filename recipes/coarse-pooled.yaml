# Table 3, row "global descriptor alone": the top-K candidates' 2D-3D matches pooled into
# one PnP, no pose clustering (the foundation's behaviour).
extends: default.yaml
name: coarse-pooled
description: Retrieval + one pooled PnP over the top-K candidates.
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
  coarse:
    pose: pooled
    clustering: {method: none}
    rerank: false
  refinement: {enabled: false}
observation_filters: []
