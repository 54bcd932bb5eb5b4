# LightGlue for ALIKED (cvg/LightGlue, Apache-2.0) through kornia instead of mutual nearest
# neighbours; the rest is recipes/aliked.yaml. `weights` is a bare file name, searched in
# $RLOCS_WEIGHTS, then in the torch hub cache (docs/learned-features.md).
extends: aliked.yaml
name: aliked-lightglue
description: ALIKED-n16 local features matched by LightGlue.
matcher:
  plugin: lightglue
  params:
    weights: aliked_lightglue.pth
