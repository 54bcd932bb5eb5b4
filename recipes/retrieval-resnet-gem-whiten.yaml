# Retrieval ablation, ResNet-GeM-ArcFace + PCA whitening: as retrieval-resnet-gem.yaml, with
# the whitening learned on the map's descriptors when the map is built and saved with it
# (rlocs/global_descriptor_state.npz). Weights: see retrieval-resnet-gem.yaml.
extends: retrieval-resnet-gem.yaml
name: retrieval-resnet-gem-whiten
description: Default recipe; retrieval by ResNet-GeM-ArcFace with PCA whitening learned on the map.
global_descriptor:
  plugin: resnet_gem
  params:
    weights: resnet_gem.pt
    depth: 50
    dim: 512
    whitening: true
    multiscale: false
    max_size: 512
