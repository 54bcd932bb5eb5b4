# Table 1 of the paper: retrieval mAP on R-Oxford5k and R-Paris6k, Medium and Hard protocols
# (the revisited ground truth, gnd_roxford5k.pkl / gnd_rparis6k.pkl). Only the rows'
# global descriptors matter here. The ResNet-GeM rows need a checkpoint written by
# `rlocs train retrieval`; the DELG row needs DELG descriptors exported as kapture global
# features (docs/recipes.md), e.g. --set 'global_descriptor.params.roots=[DIR]' on its row.
#   rlocs ablate table1 --data roxford=ROXFORD_DIR --data rparis=RPARIS_DIR
name: table1
title: Retrieval mAP on R-Oxford5k and R-Paris6k
mirrors: "Table 1 (retrieval mAP, Medium / Hard)"
metric:
  kind: retrieval_map
rows:
  - {label: DenseVLAD, recipe: retrieval-densevlad}
  - {label: DELG (precomputed), recipe: retrieval-delg-precomputed}
  - {label: ResNet-GeM-ArcFace, recipe: retrieval-resnet-gem}
  - {label: ResNet-GeM-ArcFace + whitening, recipe: retrieval-resnet-gem-whiten}
columns:
  - {group: R-Oxford5k, label: Medium, data: roxford, protocol: medium}
  - {group: R-Oxford5k, label: Hard, data: roxford, protocol: hard}
  - {group: R-Paris6k, label: Medium, data: rparis, protocol: medium}
  - {group: R-Paris6k, label: Hard, data: rparis, protocol: hard}
