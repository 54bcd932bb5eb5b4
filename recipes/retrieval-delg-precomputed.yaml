# Retrieval ablation, DELG row: descriptors computed by DELG elsewhere (e.g. the DELG
# reference code), exported as kapture global features and read by image name with the
# `precomputed` plugin (docs/recipes.md, docs/data-formats.md). The roots below are relative
# to the working directory; point them at your exported files:
#   --set 'global_descriptor.params.roots=[MAPPING_KAPTURE,QUERY_KAPTURE]'
extends: default.yaml
name: retrieval-delg-precomputed
description: Default recipe; retrieval by precomputed DELG global descriptors (2048-D).
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
global_descriptor:
  plugin: precomputed
  params:
    roots:
      - delg/mapping
      - delg/query
    feature_type: delg
    expected_dimension: 2048
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
