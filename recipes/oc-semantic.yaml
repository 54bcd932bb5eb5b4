# Table 5, row "+OC (w/ semantic)": as oc-geometric, plus the semantic consistency check
# (in Module III's per-candidate matching and in every refinement pass). The labels come
# from label PNGs shipped with the dataset (oracle semantics). The roots below are those of
# the synthetic street that `make demo` renders into demo_out/scene (paths relative to the
# working directory); for another dataset set the folders that hold its labels:
#   --set 'segmenter.params.roots=[SCENE/annotations/mapping,SCENE/annotations/query_night]'
extends: oc-geometric.yaml
name: oc-semantic
description: oc-geometric + semantic consistency with dataset label images.
segmenter:
  plugin: label_images
  params:
    roots:
      - demo_out/scene/annotations/mapping
      - demo_out/scene/annotations/query_day
      - demo_out/scene/annotations/query_night
observation_filters:
  - plugin: visibility_cone
  - plugin: semantic_consistency
  - plugin: reprojection
