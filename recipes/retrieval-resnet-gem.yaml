# Retrieval ablation, ResNet-GeM-ArcFace row (section III-A): the default recipe with the
# resnet_gem global descriptor. It has no published weights: `rlocs train retrieval --out DIR`
# writes DIR/resnet_gem.pt; `weights` is that bare file name, searched in $RLOCS_WEIGHTS and
# then the torch hub cache (docs/learned-features.md), so run with RLOCS_WEIGHTS=DIR, or
#   --set global_descriptor.params.weights=DIR/resnet_gem.pt
# depth and dim must be those the checkpoint was trained with (the loader checks them).
extends: default.yaml
name: retrieval-resnet-gem
description: Default recipe; retrieval by ResNet-GeM trained with ArcFace (no whitening).
# The paper's row retrieves once, with global_descriptor: no first tier.
first_global_descriptor: null
global_descriptor:
  plugin: resnet_gem
  params:
    weights: resnet_gem.pt
    depth: 50
    dim: 512
    whitening: false
    multiscale: false
    max_size: 512
localization:
  escalation: {enabled: false}  # the paper's row: the method without escalation
