# The default recipe with mapping pairs chosen from the known poses instead of retrieval.
extends: default.yaml
name: default-pose-pairs
description: Default recipe, mapping pairs by camera proximity.
mapping:
  pairs:
    method: pose_proximity
    top_k: 5
