# The default recipe with issue 18's escalation steps (docs/night.md): a query that is dark or
# noisy by its own statistics is extracted with SIFT tuned for night (sift-night's CLAHE,
# contrast 0.02, 8192 keypoints; same plugin, so its descriptors match the map's); a query
# whose 3 candidates give no verified pose gets 10; a weak candidate pose (6-11 inliers) is
# grown by Module IV's guided matching and kept only with 12 inliers and a spread within
# (5 cm, 0.5°). A clean query takes the default's path and gives its pose.
extends: default.yaml
name: night-escalate
description: Default recipe that escalates a dark, noisy or failing query (conditioned SIFT, more candidates, grown pose).
localization:
  escalation:
    conditioning:
      enabled: true
      max_luminance: 20.0
      min_noise: 4.5
      params: {clahe: true, contrast_threshold: 0.02, max_keypoints: 8192}
    more_candidates: {enabled: true, top_k: 10}
    grow: {enabled: true, min_seed_inliers: 6, max_iterations: 3, max_position_m: 0.05, max_rotation_deg: 0.5}
