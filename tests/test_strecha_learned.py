"""Every learned local-feature recipe localizes every query of a Strecha scene within
(0.25 m, 2°): R2D2, ALIKED, DISK, ALIKED + LightGlue, hybrid R2D2 + SIFT.

This test checks that each learned path works end to end (weights found and loaded, features
extracted, cached, matched, triangulated, localized), not how well the recipes do:
``benchmarks/local_features.py`` measures the recipes as shipped, clean and night-like
(docs/benchmarks.md). Each recipe differs from the default only in its local feature and
matcher; on this test's 2 CPU cores each runs on smaller inputs than the recipe asks
(``CPU_OVERRIDES``): R2D2 with naver's faster checkpoint at one 384-px scale and its 2,000
best keypoints (the recipe: a six-level pyramid, 5,000), ALIKED at 480 px with 384 keypoints,
DISK at 320 px with 1,024, the hybrid's SIFT at 768 px as the default's (the recipe: full
size), LightGlue with kornia's adaptive depth and width (off in the recipe, which must not
depend on the device) and DenseVLAD's codebook fitted on 20,000 descriptors (default 200,000;
retrieval among 6-8 mapping images does not need more). Measured one run at a time on
2026-12-25, each query still within (0.25 m, 2°): ALIKED + LightGlue on fountain-P11 38.9 s
-> 25.3 s (LightGlue's matching was 10.5 s of the map build at 640 px), DISK on entry-P10
38.7 s -> 24.5 s (median 4 cm), the hybrid on entry-P10 27.9 s -> 22.4 s (median 6 mm).
Each recipe runs on one scene (``SCENE_OF``), every scene by at least one recipe:
the path under test is the same on all three, and ``test_strecha.py`` runs the default
recipe on each (the 15 runs of three scenes each took over half the suite).
ALIKED and ALIKED + LightGlue share a scene, so the session's feature cache
(``strecha_cache``) serves ALIKED's features to both; the hybrid's entries are its own (the
cache is keyed by the hybrid plugin), so it extracts R2D2 again.
"""

from __future__ import annotations

import json

import pytest

from rlocs_core.cli.main import main

from .conftest import REPO, SHARED, strecha_scene

R2D2_CPU = ["weights=faster2d2_WASF_N16.pt", "max_size=384", "min_size=384"]
# Retrieval is DenseVLAD's in every recipe here; its k-means was a third of a run's time.
RETRIEVAL_CPU = ["global_descriptor.params.max_fit_descriptors=20000"]
ALIKED_CPU = ["local_feature.params.max_size=480", "local_feature.params.max_keypoints=384"]
CPU_OVERRIDES = {
    "r2d2": [f"local_feature.params.{value}" for value in R2D2_CPU],
    "aliked": ALIKED_CPU,
    "aliked-lightglue": [*ALIKED_CPU, "matcher.params.depth_confidence=0.95",
                         "matcher.params.width_confidence=0.99"],
    "disk": ["local_feature.params.max_size=320", "local_feature.params.max_keypoints=1024"],
    "hybrid-r2d2-sift": [*(f"local_feature.params.features.0.params.{value}"
                           for value in [*R2D2_CPU, "top_k=2000"]),
                         "local_feature.params.features.1.params.max_size=768"],
}

SCENE_OF = {"r2d2": "Herz-Jesus-P8", "aliked": "fountain-P11", "aliked-lightglue": "fountain-P11",
            "disk": "entry-P10", "hybrid-r2d2-sift": "entry-P10"}


@pytest.mark.slow
@pytest.mark.parametrize("recipe_name", list(CPU_OVERRIDES))
def test_learned_recipe_localizes_every_query(recipe_name, strecha_cache, tmp_path, monkeypatch):
    assert set(SCENE_OF) == set(CPU_OVERRIDES)
    scene = strecha_scene(SCENE_OF[recipe_name])
    if not (SHARED / "weights").is_dir():
        pytest.skip("../shared/weights is absent: the pretrained weights come with ../shared")
    monkeypatch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))
    out = tmp_path / "out"
    overrides = [item for value in (*CPU_OVERRIDES[recipe_name], *RETRIEVAL_CPU)
                 for item in ("--set", value)]
    assert main([
        "--quiet", "run", str(REPO / "recipes" / f"{recipe_name}.yaml"), *overrides,
        "--mapping", str(scene / "mapping"), "--query", str(scene / "query"),
        "--ground-truth", str(scene / "ground_truth" / "trajectories.txt"),
        "--out", str(out), "--cache", str(strecha_cache),
    ]) == 0
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["num_localized"] == evaluation["num_queries"] > 0
    assert evaluation["recall"][0] == 100.0, evaluation
