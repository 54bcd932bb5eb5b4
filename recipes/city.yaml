# The default recipe for maps of thousands of images (benchmarks/large_map.py, docs/benchmarks.md
# "City-scale maps"). On 50 synthetic streets (5k mapping images, 50 day + 50 night queries),
# DenseVLAD ranks an image of the right street among the top 3 for 31 of the 50 night queries,
# among the top 50 for 48: the default's 3 candidates localize 81 of 100 queries, 50 localize 96,
# for 1.06 s per query instead of 0.53 before early stop (hloc also takes the top 50 for Aachen
# at night). The candidates FM-PnP cannot verify are rejected by Module III, so more of them
# cost time, not poses.
# float16 descriptors halve the map on disk (3.1 GB instead of 5.4 GB at 5k) with the same
# recall; poses move by at most 4 mm from float32 (1 cm with 3 candidates).
extends: default.yaml
name: city
description: Default recipe for large maps - top-50 retrieval, float16 map descriptors.
# The first tier is not measured on city-scale maps yet: DenseVLAD only.
first_global_descriptor: null
mapping:
  descriptor_dtype: float16
localization:
  retrieval_top_k: 50
  # The 50 candidates are matched and solved 3 at a time, in retrieval order, and a query stops
  # once 2 verified candidates agree on its pose (a confirmed cluster, 24 inliers in all): on
  # city-1k, 4.8 candidates per query instead of 50, the same recall (docs/benchmarks.md,
  # "2026-12-21: early stop in city"). A query never confirmed still processes all 50.
  coarse:
    early_stop: {enabled: true, batch: 3, min_members: 2, min_inliers: 24}
