"""Where a query's time goes: seconds per stage and sub-step, the median of repeated runs.

Each scene is mapped once, then every query is localized ``--repeats`` times after one
untimed pass, with torch, OpenCV and BLAS pinned to ``--threads`` threads. Per step the
figure is the mean over the scene's queries of each query's median over the repeats. The
sub-steps are the ``substep`` marks of the code (``rlocs_core.execution.substeps``): decode,
grey, OpenCV's pyramid + detection + description (one call), DenseVLAD's dense SIFT,
assignment and aggregation, each candidate's matching and PnP, and per refinement
iteration the projection, visibility-cone test, guided KNN, match filters, PnP and
Monte-Carlo uncertainty. The pose errors against the ground truth are printed beside.

``--baseline DIR`` profiles another source tree too (a checkout of an earlier commit, with
its own recipes/), scene by scene alternately with this one, each in a fresh process that
maps with its own code: "before" and "after" in one run. A tree without sub-step marks
reports its stages only.

    .venv/bin/python benchmarks/query_profile.py [--scenes synthetic fountain-P11 ...]
        [--recipe default] [--repeats 5] [--threads 1] [--baseline DIR]
        [--json benchmarks/results/query_profile.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

from bench_common import STRECHA, STRECHA_SCENES, compare_trees, comparison_parser

RESULTS = Path(__file__).resolve().parent / "results" / "query_profile.json"


def pin_threads(threads: int) -> None:
    """torch, OpenCV and the BLAS under numpy/scipy, each at ``threads`` threads."""
    import cv2
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    threadpool_limits(threads)


def scene_paths(scene: str, workdir: Path) -> tuple[Path, Path, Path]:
    """(mapping dir, query dir, ground-truth trajectories) of a scene."""
    if scene == "synthetic":
        from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

        root = workdir / "synthetic"
        generate_scene(root, SyntheticSceneConfig(seed=0))
        truth = root / "ground_truth" / "query_day" / "trajectories.txt"
        return root / "mapping", root / "query_day", truth
    root = STRECHA / scene
    return root / "mapping", root / "query", root / "ground_truth" / "trajectories.txt"


def profile_query(localizer: Any, image: Any) -> tuple[dict[str, float], Any]:
    """One localization: its seconds per step (sub-steps where the tree marks them)."""
    try:
        from rlocs_core.execution.substeps import collect_substeps
    except ImportError:  # a tree from before the marks: its stages only
        result = localizer.localize_file(image)
        return dict(result.seconds), result
    with collect_substeps() as times:
        result = localizer.localize_file(image)
    return {"total": result.seconds["total"], **times.seconds}, result


def worker(scene: str, recipe_file: Path, repeats: int, threads: int) -> dict[str, Any]:
    """Map ``scene`` with the recipe, localize its queries repeatedly: per-step seconds per
    query and each query's pose error (m, degrees; None: no pose)."""
    from rlocs_core.geometry import position_error, rotation_error_deg
    from rlocs_core.io.sessions import read_session, read_trajectories
    from rlocs_core.localization.localizer import Localizer
    from rlocs_core.mapping import build_map
    from rlocs_core.maps.storage import load_map
    from rlocs_core.registry.recipes import load_recipe

    pin_threads(threads)
    recipe = load_recipe(recipe_file)
    with tempfile.TemporaryDirectory() as tmp:
        mapping, queries, truth_file = scene_paths(scene, Path(tmp))
        build_map(recipe, mapping, Path(tmp) / "map", None, show_progress=False)
        localizer = Localizer(load_map(Path(tmp) / "map"), recipe)
        images = read_session(queries, require_poses=False).images
        truth = read_trajectories(truth_file)
        errors = {}
        for image in images:  # untimed: caches, the retrieval index, lazy imports
            pose = localizer.localize_file(image).cam_from_world
            errors[image.name] = None if pose is None else (
                position_error(pose, truth[image.key]), rotation_error_deg(pose, truth[image.key]))
        runs: dict[str, list[dict[str, float]]] = {image.name: [] for image in images}
        for _ in range(repeats):
            for image in images:
                runs[image.name].append(profile_query(localizer, image)[0])
    return {"seconds": per_query_seconds(runs), "pose_errors": errors}


def per_query_seconds(runs: dict[str, list[dict[str, float]]]) -> dict[str, float]:
    """Per step, the mean over queries of each query's median over its runs (a step a run
    did not take counts as 0 s there)."""
    steps: list[str] = []
    for query_runs in runs.values():
        for run in query_runs:
            steps.extend(step for step in run if step not in steps)
    return {step: statistics.fmean(statistics.median(run.get(step, 0.0) for run in query_runs)
                                   for query_runs in runs.values())
            for step in steps}


def run_worker(tree: Path, scene: str, args: argparse.Namespace) -> dict[str, Any]:
    """``worker`` in a fresh process that imports rlocs from ``tree``, with its recipe."""
    named = tree / "recipes" / f"{args.recipe}.yaml"
    recipe = Path(args.recipe).resolve() if Path(args.recipe).is_file() else named
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])}
    answer = subprocess.run(
        [sys.executable, __file__, "--worker", scene, str(recipe), str(args.repeats),
         str(args.threads)], env=environment, check=True, capture_output=True, text=True)
    return json.loads(answer.stdout.splitlines()[-1])


def print_table(trees: dict[str, dict[str, dict[str, Any]]]) -> None:
    """Seconds per query per step (rows, indented by depth) and tree/scene (columns)."""
    columns = [(tree, scene) for tree, scenes in trees.items() for scene in scenes]
    steps: list[str] = []
    for tree, scene in columns:
        steps.extend(s for s in trees[tree][scene]["seconds"] if s not in steps)
    top = [s for s in steps if "/" not in s]
    ordered = [s for t in top for s in steps if s == t or s.startswith(t + "/")]
    labels = [f"{tree}:{scene}" if len(trees) > 1 else scene for tree, scene in columns]
    width = max(len(s) for s in ordered) + 2
    print(f"{'seconds per query':<{width}}" + "".join(f"{label:>24}" for label in labels))
    for step in ordered:
        name = "  " * step.count("/") + step.rsplit("/", 1)[-1]
        print(f"{name:<{width}}" + "".join(
            f"{trees[t][s]['seconds'].get(step, 0.0):>24.4f}" for t, s in columns))
    for label, pick in (("median error (m, deg)", statistics.median), ("max error (m, deg)", max)):
        print(f"{label:<{width}}" + "".join(
            f"{_errors(trees[t][s]['pose_errors'], pick):>24}" for t, s in columns))


def _errors(errors: dict[str, Any], pick: Any) -> str:
    """``pick`` (median, max) of the position and rotation errors; queries without a pose
    are counted apart."""
    found = [e for e in errors.values() if e is not None]
    missing = len(errors) - len(found)
    if not found:
        return "no pose"
    text = f"{pick(e[0] for e in found):.4f}, {pick(e[1] for e in found):.3f}"
    return text + (f" ({missing} lost)" if missing else "")


def main() -> None:
    if sys.argv[1:2] == ["--worker"]:
        warnings.simplefilter("ignore")  # the learned step's skip warning, once per process
        scene, recipe, repeats, threads = sys.argv[2:6]
        print(json.dumps(worker(scene, Path(recipe), int(repeats), int(threads))))
        return
    parser = comparison_parser(__doc__, ["synthetic", *STRECHA_SCENES], 5, RESULTS)
    parser.add_argument("--recipe", default="default",
                        help="a recipe of each tree's recipes/, or a file used for both")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    compare_trees(args, lambda tree, scene: run_worker(tree, scene, args), print_table,
                  {"recipe": args.recipe, "threads": args.threads})

if __name__ == "__main__":
    main()
