"""Accuracy on the real Strecha scenes: `rlocs run` with the default recipe.

These scenes are clean, so every query must land within (0.25 m, 2°) with a median
position error under 1 cm (issue #2); slower than the unit tests, still part of make test.
"""

import json

import pytest

from rlocs_core.cli.main import main

from .conftest import DEFAULT_RECIPE, strecha_scene


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fountain-P11", "Herz-Jesus-P8", "entry-P10"])
def test_default_recipe_localizes_every_query(name, strecha_cache, tmp_path):
    scene = strecha_scene(name)
    out = tmp_path / "out"
    code = main([
        "--quiet", "run", str(DEFAULT_RECIPE), "--mapping", str(scene / "mapping"),
        "--query", str(scene / "query"),
        "--ground-truth", str(scene / "ground_truth" / "trajectories.txt"),
        "--out", str(out), "--cache", str(strecha_cache),
    ])
    assert code == 0
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["thresholds"] == [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]
    assert evaluation["recall"][0] == 100.0
    assert evaluation["num_localized"] == evaluation["num_queries"] > 0
    assert evaluation["median_position_error_m"] < 0.01
    assert evaluation["seconds_per_query"] > 0
    assert evaluation["versions"]["local_feature"]["package"] == "rlocs"
    for stage in ("extraction", "retrieval", "matching", "pose"):
        assert stage in evaluation["seconds_per_stage"]
    records = json.loads((out / "localization" / "queries.json").read_text())
    assert all(r["localized"] and r["num_inliers"] >= 12 for r in records)
    ltvl = (out / "localization" / "results_ltvl.txt").read_text().splitlines()
    assert len(ltvl) == evaluation["num_queries"] and len(ltvl[0].split()) == 8
    assert "versions" in (out / "recipe.yaml").read_text()
