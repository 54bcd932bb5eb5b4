# Table 3, row "+ DBSCAN": FM-PnP per candidate, DBSCAN over the candidate poses, a final
# PnP over the winning cluster; candidates keep their retrieval order.
extends: default.yaml
name: coarse-dbscan
description: Retrieval + FM-PnP per candidate + DBSCAN pose clustering.
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
  coarse:
    pose: per_candidate
    clustering: {method: dbscan}
    rerank: false
  refinement: {enabled: false}
observation_filters: []
