"""Table 5 on hard queries: the coarse stage alone against +OC refinement.

Per scene: the map is built once (with the semantic recipe where the scene has label images,
so every recipe can run on it), then each recipe localizes the clean queries and their
night-like variants (rlocs_core.datasets.night; the synthetic street's own night queries
too). Reported: recall at the paper's and at finer thresholds, medians, seconds per stage,
and for refining recipes the share of queries whose position error fell or rose from the
coarse pose to the refined one.

    .venv/bin/python benchmarks/hard_queries.py [--recipes coarse-full oc-geometric ...]
        [--scenes synthetic fountain-P11 ...] [--json benchmarks/results/hard_queries.json]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from bench_common import (
    FINE_THRESHOLDS,
    PAPER_THRESHOLDS,
    STRECHA,
    STRECHA_SCENES,
    QuerySet,
    RecipeRun,
    build_scene_map,
    load_recipes,
    localize_with,
    pose_errors,
    print_runs,
    record_pose,
    run_json,
    truth_by_name,
    write_results,
)

from rlocs_core.datasets.night import NIGHT_PRESETS, make_night_session
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

STAGES = ["extraction", "segmentation", "retrieval", "matching", "pose", "refinement", "total"]
SEMANTIC_RECIPES = {"oc-semantic"}
# The strengths of docs/benchmarks.md's Table 5 (the `issue7` preset is local_features.py's).
TABLE5_PRESETS = ["moderate", "dark"]
# Below this change in position error a refinement neither helped nor hurt.
UNCHANGED_M = 1e-4


def scene_sets(name: str, workdir: Path) -> tuple[Path, list[QuerySet], list[str]] | None:
    """(mapping dir, query sets, label roots) of one scene; label roots empty if none."""
    if name == "synthetic":
        root = generate_scene(workdir / "synthetic", SyntheticSceneConfig(seed=0))
        sets = [QuerySet(f"synthetic/{s}", root / s,
                         root / "ground_truth" / s / "trajectories.txt")
                for s in ("query_day", "query_night")]
        sets += night_variants(sets[0], workdir, TABLE5_PRESETS)
        labels = [str(root / "annotations" / s) for s in ("mapping", "query_day", "query_night")]
        return root / "mapping", sets, labels
    root = STRECHA / name
    if not root.is_dir():
        print(f"skipping {name}: {root} is absent")
        return None
    day = QuerySet(name, root / "query", root / "ground_truth" / "trajectories.txt")
    return root / "mapping", [day, *night_variants(day, workdir, TABLE5_PRESETS)], []


def night_variants(day: QuerySet, workdir: Path,
                   presets: list[str] | None = None) -> list[QuerySet]:
    """The day queries made night-like at each preset strength (default: all); same ground
    truth.

    Label images are keyed by name, so the synthetic street's labels still apply."""
    return [QuerySet(f"{day.label}/{preset}",
                     make_night_session(day.query_dir, workdir / "night" / day.label / preset,
                                        NIGHT_PRESETS[preset]), day.ground_truth)
            for preset in (presets if presets is not None else list(NIGHT_PRESETS))]


def refinement_effect(run: RecipeRun) -> dict[str, float] | None:
    """Shares of localized queries whose error fell / rose through refinement."""
    truth = truth_by_name(run.query_set)
    changes = []
    for record in run.records:
        if record["localized"] and record["refinement"] and record["name"] in truth:
            before = pose_errors(record_pose(record, "coarse"), truth[record["name"]])[0]
            after = pose_errors(record_pose(record), truth[record["name"]])[0]
            changes.append(after - before)
    if not changes:
        return None
    changes = np.array(changes)
    return {"fell": float(np.mean(changes < -UNCHANGED_M)),
            "rose": float(np.mean(changes > UNCHANGED_M)), "queries": len(changes)}


def run_scene(name: str, names: list[str], workdir: Path) -> list[RecipeRun]:
    found = scene_sets(name, workdir)
    if found is None:
        return []
    mapping, sets, labels = found
    overrides = [f"segmenter.params.roots={labels}"]
    wanted = [n for n in names if labels or n not in SEMANTIC_RECIPES]
    # Recipes with a segmenter read this scene's label images; the others stay as they are.
    recipes = [load_recipes([n], overrides)[0] if r.segmenter else r
               for n, r in zip(wanted, load_recipes(wanted), strict=True)]
    map_recipe = load_recipes(["oc-semantic"], overrides)[0] if labels else recipes[0]
    map_dir = build_scene_map(map_recipe, mapping, workdir / "maps" / name)
    return [localize_with(recipe, map_dir, query_set,
                          workdir / "runs" / recipe.name / query_set.label,
                          PAPER_THRESHOLDS + FINE_THRESHOLDS)
            for recipe in recipes for query_set in sets]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+",
                        default=["coarse-full", "oc-geometric", "oc-semantic"])
    parser.add_argument("--scenes", nargs="+", default=["synthetic", *STRECHA_SCENES])
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "hard_queries.json")
    args = parser.parse_args()
    runs = []
    with tempfile.TemporaryDirectory(prefix="rlocs-hard-") as tmp:
        for scene in args.scenes:
            runs.extend(run_scene(scene, args.recipes, Path(tmp)))
        effects = [refinement_effect(run) for run in runs]  # reads the query sessions
    print_runs(runs, STAGES)
    print("\nrefinement: share of localized queries whose position error fell / rose")
    for run, effect in zip(runs, effects, strict=True):
        if effect is not None:
            print(f"  {run.row().label:<48} fell {100 * effect['fell']:5.1f}%  "
                  f"rose {100 * effect['rose']:5.1f}%  of {effect['queries']}")
    write_results(args.json, {"recipes": args.recipes, "results": [
        {**run_json(run), "refinement_effect": effect}
        for run, effect in zip(runs, effects, strict=True)]})


if __name__ == "__main__":
    main()
