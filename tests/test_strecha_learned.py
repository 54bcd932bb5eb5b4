"""Every learned local-feature recipe localizes every query of the three Strecha scenes
within (0.25 m, 2°) (issue 7): R2D2, ALIKED, DISK, ALIKED + LightGlue, hybrid R2D2 + SIFT.

Each recipe differs from the default only in its local feature and matcher. On this test's
2 CPU cores the networks run at a smaller ``max_size`` (and R2D2 with naver's faster
checkpoint) than the recipes ask; ``benchmarks/local_features.py`` measures the recipes
clean and night-like. The feature cache is the session's (``strecha_cache``), so ALIKED's
features serve ALIKED + LightGlue too.
"""

from __future__ import annotations

import json

import pytest

from rlocs_core.cli.main import main

from .conftest import REPO, SHARED, strecha_scene

SCENES = ["fountain-P11", "Herz-Jesus-P8", "entry-P10"]
CPU_MAX_SIZE = 640
R2D2_CPU = ["weights=faster2d2_WASF_N16.pt", f"max_size={CPU_MAX_SIZE}"]
CPU_OVERRIDES = {
    "r2d2": [f"local_feature.params.{value}" for value in R2D2_CPU],
    "aliked": [f"local_feature.params.max_size={CPU_MAX_SIZE}"],
    "aliked-lightglue": [f"local_feature.params.max_size={CPU_MAX_SIZE}"],
    "disk": [f"local_feature.params.max_size={CPU_MAX_SIZE}"],
    "hybrid-r2d2-sift": [f"local_feature.params.features.0.params.{value}"
                         for value in R2D2_CPU],
}


@pytest.mark.slow
@pytest.mark.parametrize("scene_name", SCENES)
@pytest.mark.parametrize("recipe_name", list(CPU_OVERRIDES))
def test_learned_recipe_localizes_every_query(recipe_name, scene_name, strecha_cache, tmp_path,
                                              monkeypatch):
    scene = strecha_scene(scene_name)
    if not (SHARED / "weights").is_dir():
        pytest.skip("../shared/weights is absent: the pretrained weights come with ../shared")
    monkeypatch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))
    out = tmp_path / "out"
    overrides = [item for value in CPU_OVERRIDES[recipe_name] for item in ("--set", value)]
    assert main([
        "--quiet", "run", str(REPO / "recipes" / f"{recipe_name}.yaml"), *overrides,
        "--mapping", str(scene / "mapping"), "--query", str(scene / "query"),
        "--ground-truth", str(scene / "ground_truth" / "trajectories.txt"),
        "--out", str(out), "--cache", str(strecha_cache),
    ]) == 0
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["num_localized"] == evaluation["num_queries"] > 0
    assert evaluation["recall"][0] == 100.0, evaluation
