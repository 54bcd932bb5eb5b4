"""Every learned local-feature recipe localizes every query of a Strecha scene within
(0.25 m, 2°): R2D2, ALIKED, DISK, ALIKED + LightGlue, hybrid R2D2 + SIFT.

This test checks that each learned path works end to end (weights found and loaded, features
extracted, cached, matched, triangulated, localized), not how well the recipes do:
``benchmarks/local_features.py`` measures the recipes as shipped, clean and night-like
(docs/benchmarks.md). Each recipe differs from the default only in its local feature and
matcher; on this test's 2 CPU cores each runs on smaller inputs than the recipe asks
(``CPU_OVERRIDES``): R2D2 with naver's faster checkpoint at one 384-px scale (the recipe's
pyramid is six levels), ALIKED at 640 px with 384 keypoints (LightGlue's cost grows with
them), DISK at 384 px with 1024, and DenseVLAD's codebook fitted on 20,000 descriptors
(default 200,000; retrieval among 6-8 mapping images does not need more). Measured on
fountain-P11: 1.3-2.1x less CPU per run than at 640 px with the recipes' keypoints
(docs/benchmarks.md, "Test suite"), every query still within (0.25 m, 2°) on every
scene. On 2026-12-25 DISK went from 512 px and 2048 keypoints to 384 and 1024 (entry-P10's
run 39 s to 26 s, its worst query 3.8 cm off) and ALIKED from 512 keypoints to 384
(ALIKED + LightGlue on fountain-P11 39 s to 32 s, its worst query 4 mm off); R2D2 from
512 px to 384 (the R2D2 and hybrid runs 62 s to 48 s together, every query still within
(0.25 m, 2°)).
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
ALIKED_CPU = ["local_feature.params.max_size=640", "local_feature.params.max_keypoints=384"]
CPU_OVERRIDES = {
    "r2d2": [f"local_feature.params.{value}" for value in R2D2_CPU],
    "aliked": ALIKED_CPU,
    "aliked-lightglue": ALIKED_CPU,
    "disk": ["local_feature.params.max_size=384", "local_feature.params.max_keypoints=1024"],
    "hybrid-r2d2-sift": [f"local_feature.params.features.0.params.{value}"
                         for value in R2D2_CPU],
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
