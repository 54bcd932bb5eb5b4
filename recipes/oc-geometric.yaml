# Table 5, row "+OC (w/o semantic)": the full coarse stage, then Module IV with the
# geometric observation constraints (visibility cones, shrinking reprojection threshold).
extends: coarse-full.yaml
name: oc-geometric
description: Full coarse stage + iterative refinement with geometric observation constraints.
localization:
  refinement: {enabled: true}
observation_filters:
  - plugin: visibility_cone
  - plugin: reprojection
