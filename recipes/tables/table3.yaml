# Table 3 of the paper: retrieval schemes followed by the same localization, day / night, on
# Aachen Day-Night v1.1 (hidden poses: its cells write the benchmark site's submission file,
# which the site splits into day and night). The rows are the coarse-stage recipes: the
# global descriptor's candidates pooled into one PnP ("DELG" in the paper, whose DELG
# descriptors a user can plug in with the `precomputed` global descriptor, docs/recipes.md),
# + DBSCAN over per-candidate poses, and the full coarse stage (+ re-ranking).
#   rlocs ablate table3 --data strecha=../shared/datasets/strecha/fountain-P11 \
#       --data street=demo_out/scene [--data aachen=AACHEN_V1_1_DIR]
name: table3
title: Re-localization accuracy using different retrieval schemes
mirrors: "Table 3 (Aachen Day-Night v1.1, retrieval schemes)"
metric:
  kind: localization_recall
  thresholds: [[0.25, 2], [0.5, 5], [5, 10]]
rows:
  - {label: Global descriptor (pooled PnP), recipe: coarse-pooled}
  - {label: + DBSCAN, recipe: coarse-dbscan}
  - {label: Ours (+ DBSCAN + re-rank), recipe: coarse-full}
# The paper's thresholds saturate on the project's small clean scenes (errors of millimetres,
# docs/benchmarks.md), so their columns use thresholds 50x finer: (5 mm, 0.05°) / (1 cm, 0.1°)
# / (5 cm, 0.5°).
columns:
  - {group: Aachen v1.1, label: Day, data: aachen, subset: "*day/*"}
  - {group: Aachen v1.1, label: Night, data: aachen, subset: "*night/*"}
  - {group: Strecha, label: clean, data: strecha,
     thresholds: &fine [[0.005, 0.05], [0.01, 0.1], [0.05, 0.5]]}
  - {group: Strecha, label: night-like, data: strecha, night: dark,
     thresholds: *fine}
  - {group: Synthetic street, label: day, data: street, query: query_day,
     thresholds: *fine}
  - {group: Synthetic street, label: night, data: street, query: query_night,
     thresholds: *fine}
