# Table 3, row "ours": FM-PnP per candidate + DBSCAN + spatial-verification re-ranking.
# Also Table 5's baseline: the full coarse stage without observation constraints.
extends: default.yaml
name: coarse-full
description: Full coarse stage (FM-PnP + DBSCAN + re-rank), no refinement.
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
  coarse:
    pose: per_candidate
    clustering: {method: dbscan}
    rerank: true
  # the paper's Module IV, for the rows that turn it on (oc-*): it always iterates
  refinement: {enabled: false, certain: null}
observation_filters: []
