"""A whole query session's wall clock: seconds per query with one and with several workers.

Each scene is mapped once per tree with its default recipe, then its query session is
localized by ``localize_session`` (what ``rlocs localize`` runs) once untimed, then with each
``execution.workers`` count in turn, ``--repeats`` times. Reported per tree, scene and worker
count: the session's wall-clock seconds per query (the median of the repeats), each query's
own mean latency (``seconds.total``), and whether the poses equal those of one worker. The
library threads are left at their default (one per core): what a user's run gets.

``--baseline DIR`` runs another source tree too (a checkout of an earlier commit), scene by
scene alternately with this one, each in a fresh process that maps with its own code.

    .venv/bin/python benchmarks/session_throughput.py [--scenes pavilion-midday ...]
        [--workers 1 2] [--repeats 3] [--baseline DIR]
        [--json benchmarks/results/session_throughput.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

from bench_common import REPO, STRECHA_SCENES, compare_trees, comparison_parser

RESULTS = Path(__file__).resolve().parent / "results" / "session_throughput.json"
PAVILION = REPO.parent / "shared" / "datasets" / "pavilion"
SCENES = ["pavilion-midday", "pavilion-night", *STRECHA_SCENES]
# The source tree a worker process runs (its recipes/ too).
TREE = Path(os.environ.get("RLOCS_TREE", REPO))


def scene_dirs(scene: str) -> tuple[Path, Path]:
    """(mapping dir, query dir) of a scene; the pavilion's lightings share one mapping."""
    if scene.startswith("pavilion-"):
        lighting = scene.removeprefix("pavilion-")
        return PAVILION / "chair-midday" / "mapping", PAVILION / f"chair-{lighting}" / "query"
    root = REPO.parent / "shared" / "datasets" / "strecha" / scene
    return root / "mapping", root / "query"


def worker(scene: str, workers: list[int], repeats: int) -> dict[str, Any]:
    """Map ``scene`` with this tree's default recipe and localize its session with each
    worker count: per count, wall seconds per query (median), mean latency, same poses."""
    from rlocs_core.mapping import build_map
    from rlocs_core.registry.recipes import load_recipe

    recipe = load_recipe(TREE / "recipes" / "default.yaml")
    mapping, queries = scene_dirs(scene)
    answer: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        build_map(recipe, mapping, Path(tmp) / "map", None, show_progress=False)
        runs = iter(range(1_000_000))
        timed_runs = [(None, workers[0])] + [(c, c) for c in workers]  # first: untimed
        reference = None
        for label, count in timed_runs:
            run_recipe = recipe.model_copy(update={"execution": recipe.execution.model_copy(
                update={"workers": count})})
            measured = [_timed_session(run_recipe, Path(tmp), queries, next(runs))
                        for _ in range(repeats if label else 1)]
            poses = measured[-1]["poses"]
            reference = reference or poses
            if label is not None:
                answer[str(label)] = {
                    "wall_seconds_per_query": statistics.median(m["wall"] for m in measured),
                    "latency_seconds": statistics.median(m["latency"] for m in measured),
                    "num_queries": measured[-1]["queries"], "num_localized": len(poses),
                    "same_poses": poses == reference}
    return answer


def _timed_session(recipe: Any, tmp: Path, queries: Path, index: int) -> dict[str, Any]:
    """One ``localize_session``: wall seconds per query without the map's loading, mean
    latency, and the poses (rotation and translation entries per query)."""
    from rlocs_core.localization.session import localize_session

    clock = time.perf_counter()
    run = localize_session(recipe, tmp / "map", queries, tmp / f"out-{index}",
                           show_progress=False)
    wall = time.perf_counter() - clock - run.map_load_seconds
    return {"wall": wall / len(run.results), "latency": run.seconds_per_query,
            "queries": len(run.results),
            "poses": {name: [*pose.rotation.ravel().tolist(), *pose.translation.tolist()]
                      for name, pose in run.estimates.items()}}


def run_worker(tree: Path, scene: str, args: argparse.Namespace) -> dict[str, Any]:
    """``worker`` in a fresh process that imports rlocs from ``tree``."""
    environment = {**os.environ, "PYTHONPATH": str(tree), "RLOCS_TREE": str(tree)}
    answer = subprocess.run(
        [sys.executable, __file__, "--worker", scene, ",".join(map(str, args.workers)),
         str(args.repeats)], env=environment, check=True, capture_output=True, text=True)
    return json.loads(answer.stdout.splitlines()[-1])


def print_table(results: dict[str, dict[str, dict[str, Any]]]) -> None:
    print(f"{'tree':<10}{'scene':<18}{'workers':>8}{'wall s/query':>14}{'latency s':>11}"
          f"{'localized':>11}{'same poses':>12}")
    for tree, scenes in results.items():
        for scene, counts in scenes.items():
            for count, row in counts.items():
                print(f"{tree:<10}{scene:<18}{count:>8}{row['wall_seconds_per_query']:>14.3f}"
                      f"{row['latency_seconds']:>11.3f}"
                      f"{row['num_localized']:>6} / {row['num_queries']:<3}"
                      f"{row['same_poses']!s:>10}")


def main() -> None:
    if sys.argv[1:2] == ["--worker"]:
        warnings.simplefilter("ignore")  # the learned step's skip warning, once per process
        scene, workers, repeats = sys.argv[2:5]
        print(json.dumps(worker(scene, [int(w) for w in workers.split(",")], int(repeats))))
        return
    parser = comparison_parser(__doc__, SCENES, 3, RESULTS)
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    args = parser.parse_args()
    compare_trees(args, lambda tree, scene: run_worker(tree, scene, args), print_table,
                  {"workers": args.workers})

if __name__ == "__main__":
    main()
