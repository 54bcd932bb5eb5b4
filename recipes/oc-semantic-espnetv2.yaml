# Table 5, row "+OC (w/ semantic)" with predicted semantics: as oc-semantic, but the labels
# come from ESPNetv2 (EdgeNets' Cityscapes checkpoint, s=2.0) instead of label files shipped
# with the dataset, so it runs on any images. The segmenter labels every mapping image (the
# map's points carry the labels voted over their tracks) and every query; the semantic
# consistency check then rejects matches across label groups and on dynamic classes.
# Weights: espnetv2_s_2.0_city_1024x512.pth, found in $RLOCS_WEIGHTS or the torch hub cache
# (docs/segmentation.md). On a CPU, `--set segmenter.params.max_size=512` segments faster.
extends: oc-semantic.yaml
name: oc-semantic-espnetv2
description: oc-geometric + semantic consistency with ESPNetv2 (Cityscapes) labels.
segmenter:
  plugin: espnetv2
  params:
    scale: 2.0
