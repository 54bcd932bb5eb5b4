# Retrieval ablation, DenseVLAD row: the default recipe as it is (dense RootSIFT VLAD with a
# 64-word codebook fitted on the mapping images). The retrieval-*.yaml recipes differ from
# default.yaml only in global_descriptor (docs/retrieval.md).
extends: default.yaml
name: retrieval-densevlad
description: Default recipe; retrieval by DenseVLAD (the retrieval ablations' baseline).
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
global_descriptor:
  plugin: densevlad
  params:
    clusters: 64
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
