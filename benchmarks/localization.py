"""Accuracy and speed of one or more recipes on the synthetic street and each Strecha scene.

Each scene is mapped once (with the first recipe; the others must share its mapping and
features) and localized with every recipe, so the figures of a row are comparable with the
rows above it: same map, same machine, same run. Prints the paper's table with finer
thresholds too, seconds per stage, and writes JSON.

    .venv/bin/python benchmarks/localization.py [--recipes coarse-pooled coarse-full ...]
        [--scenes synthetic fountain-P11 ...] [--json benchmarks/results/localization.json]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench_common import (
    FINE_THRESHOLDS,
    PAPER_THRESHOLDS,
    STRECHA,
    STRECHA_SCENES,
    QuerySet,
    build_scene_map,
    load_recipes,
    localize_with,
    print_runs,
    run_json,
    write_results,
)

from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

STAGES = ["read", "extraction", "retrieval", "matching", "pose", "refinement", "total"]


def query_sets(scene: str, workdir: Path) -> tuple[Path, list[QuerySet]] | None:
    if scene == "synthetic":
        root = workdir / "synthetic"
        generate_scene(root, SyntheticSceneConfig(seed=0))
        return root / "mapping", [
            QuerySet(f"synthetic/{s}", root / s, root / "ground_truth" / s / "trajectories.txt")
            for s in ("query_day", "query_night")]
    root = STRECHA / scene
    if not root.is_dir():
        print(f"skipping {scene}: {root} is absent")
        return None
    return root / "mapping", [QuerySet(scene, root / "query",
                                       root / "ground_truth" / "trajectories.txt")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["coarse-pooled", "coarse-full"])
    parser.add_argument("--scenes", nargs="+", default=["synthetic", *STRECHA_SCENES])
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "localization.json")
    args = parser.parse_args()
    recipes = load_recipes(args.recipes)
    thresholds = PAPER_THRESHOLDS + FINE_THRESHOLDS
    runs = []
    with tempfile.TemporaryDirectory(prefix="rlocs-benchmark-") as tmp:
        workdir = Path(tmp)
        for scene in args.scenes:
            found = query_sets(scene, workdir)
            if found is None:
                continue
            mapping, sets = found
            map_dir = build_scene_map(recipes[0], mapping, workdir / "maps" / scene)
            for recipe in recipes:
                for query_set in sets:
                    out = workdir / "runs" / recipe.name / query_set.label
                    runs.append(localize_with(recipe, map_dir, query_set, out, thresholds))
    print(f"recipes {', '.join(args.recipes)}")
    print_runs(runs, STAGES)
    write_results(args.json, {"recipes": args.recipes, "results": [run_json(r) for r in runs]})


if __name__ == "__main__":
    main()
