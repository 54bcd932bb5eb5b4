"""Accuracy and speed of a recipe on the synthetic scene and on each Strecha scene.

Prints, per query set, the threshold table, median errors and seconds per stage
(extraction, retrieval, matching, pose), and writes everything as JSON.

    .venv/bin/python benchmarks/localization.py [--recipe recipes/default.yaml]
        [--scenes synthetic fountain-P11 ...] [--json benchmarks/results/localization.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from rlocs_core import __version__
from rlocs_core.recipe import load_recipe
from rlocs_core.report import format_table
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene
from rlocs_core.workflows import DEFAULT_RECIPE, run_pipeline

STRECHA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "strecha"
STRECHA_SCENES = ["fountain-P11", "Herz-Jesus-P8", "entry-P10"]
STAGES = ["read", "extraction", "retrieval", "matching", "pose", "total"]


def query_sets(scene: str, workdir: Path) -> tuple[Path, list[tuple[str, Path, Path]]] | None:
    if scene == "synthetic":
        root = workdir / "synthetic"
        generate_scene(root, SyntheticSceneConfig(seed=0))
        sets = [(f"synthetic/{s}", root / s, root / "ground_truth" / s / "trajectories.txt")
                for s in ("query_day", "query_night")]
        return root / "mapping", sets
    root = STRECHA / scene
    if not root.is_dir():
        print(f"skipping {scene}: {root} is absent")
        return None
    return root / "mapping", [(scene, root / "query", root / "ground_truth" / "trajectories.txt")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", type=Path, default=DEFAULT_RECIPE)
    parser.add_argument("--scenes", nargs="+", default=["synthetic", *STRECHA_SCENES])
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "localization.json")
    args = parser.parse_args()
    recipe = load_recipe(args.recipe)
    rows, records = [], []
    with tempfile.TemporaryDirectory(prefix="rlocs-benchmark-") as tmp:
        workdir = Path(tmp)
        for scene in args.scenes:
            found = query_sets(scene, workdir)
            if found is None:
                continue
            mapping, sets = found
            out = workdir / "runs" / scene
            start = time.perf_counter()
            # No feature cache: every figure includes extraction from the image on disk.
            scene_rows = run_pipeline(recipe, mapping, sets, out, None,
                                      list(recipe.evaluation.thresholds), show_progress=False)
            wall = time.perf_counter() - start
            for _row, (label, _, _) in zip(scene_rows, sets, strict=True):
                target = out if len(sets) == 1 else out / label
                evaluation = json.loads((target / "evaluation.json").read_text())
                records.append({"query_set": label, "wall_seconds_scene": wall,
                                **{k: v for k, v in evaluation.items() if k != "per_query"}})
            rows.extend(scene_rows)
    print(f"recipe {recipe.name} ({args.recipe}), rlocs {__version__}, "
          f"{platform.processor() or platform.machine()}")
    print(format_table(rows))
    print()
    print(f"{'seconds per query':<26}" + "".join(f"{s:>11}" for s in STAGES) + f"{'map load':>10}")
    for record in records:
        stages = record["seconds_per_stage"]
        print(f"{record['query_set']:<26}" + "".join(f"{stages[s]:>11.3f}" for s in STAGES)
              + f"{record['map_load_seconds']:>10.3f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"recipe": recipe.name, "rlocs_version": __version__,
                                     "results": records}, indent=2))
    print(f"\nwritten {args.json}")


if __name__ == "__main__":
    main()
