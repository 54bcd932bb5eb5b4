# Table 5 of the paper: the coarse stage alone, then +OC without and with semantics, on InLoc
# (duc1 / duc2). InLoc keeps its query poses hidden, so its cells write the benchmark site's
# submission files (the site splits duc1 / duc2 itself). The other columns are the data this
# project has: Strecha scenes clean and night-like, the synthetic street day and night.
#   rlocs ablate table5 --data strecha=../shared/datasets/strecha/fountain-P11 \
#       --data street=demo_out/scene [--data inloc=INLOC_DIR]
# The semantic row reads the label images the synthetic street ships ({data} is each
# column's dataset directory); an image without one (a Strecha scene, a user's own data) is
# labelled by ESPNetv2 (Cityscapes, s=2.0, at most 512 px; weights from $RLOCS_WEIGHTS or the
# torch hub cache, docs/segmentation.md), the segmenter's `fallback`.
name: table5
title: Re-localization accuracy with observation constraints
mirrors: "Table 5 (InLoc, observation constraints)"
metric:
  kind: localization_recall
  thresholds: [[0.25, 2], [0.5, 5], [5, 10]]
rows:
  - label: Baseline
    recipe: coarse-full
  - label: +OC (w/o semantic)
    recipe: oc-geometric
  - label: +OC (w/ semantic)
    recipe: oc-semantic
    set:
      - "segmenter.params.roots=[{data}/annotations/mapping, {data}/annotations/query_day, {data}/annotations/query_night, {data}/annotations/query]"
      - "segmenter.params.fallback={plugin: espnetv2, params: {scale: 2.0, max_size: 512}}"
# The paper's thresholds saturate on the project's small clean scenes (errors of millimetres,
# docs/benchmarks.md), so their columns use thresholds 50x finer: (5 mm, 0.05°) / (1 cm, 0.1°)
# / (5 cm, 0.5°).
columns:
  # InLoc's own thresholds, as the benchmark site scores it (the paper's Table 5 heading
  # prints Aachen's; its Table 6 gives InLoc's).
  - {group: InLoc, label: duc1, data: inloc, thresholds: &inloc [[0.25, 10], [0.5, 10], [5, 10]]}
  - {group: InLoc, label: duc2, data: inloc, thresholds: *inloc}
  - {group: Strecha, label: clean, data: strecha,
     thresholds: &fine [[0.005, 0.05], [0.01, 0.1], [0.05, 0.5]]}
  - {group: Strecha, label: night-like, data: strecha, night: dark,
     thresholds: *fine}
  - {group: Synthetic street, label: day, data: street, query: query_day,
     thresholds: *fine}
  - {group: Synthetic street, label: night, data: street, query: query_night,
     thresholds: *fine}
