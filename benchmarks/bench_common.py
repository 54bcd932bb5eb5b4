"""What the benchmark scripts share: one map per scene, several recipes localized on it,
evaluation at any thresholds, and per-query diagnostics read back from ``queries.json``."""

from __future__ import annotations

import argparse
import json
import platform
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rlocs_core import __version__
from rlocs_core.config.recipe import Recipe
from rlocs_core.evaluation.recall import Evaluation, evaluate
from rlocs_core.evaluation.tables import ReportRow, format_table
from rlocs_core.geometry import Pose, position_error, rotation_error_deg
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization.session import QUERY_RECORDS, localize_session
from rlocs_core.mapping import build_map
from rlocs_core.registry.recipes import load_recipe

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
STRECHA = REPO.parent / "shared" / "datasets" / "strecha"
STRECHA_SCENES = ["fountain-P11", "Herz-Jesus-P8", "entry-P10"]
FINE_THRESHOLDS = [(0.05, 0.5), (0.1, 1.0)]
PAPER_THRESHOLDS = [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)]


@dataclass(frozen=True)
class QuerySet:
    label: str
    query_dir: Path
    ground_truth: Path


@dataclass
class RecipeRun:
    """One recipe on one query set: its evaluation and the per-query records."""

    recipe: str
    query_set: QuerySet
    evaluation: Evaluation
    records: list[dict[str, Any]]
    seconds_per_query: float
    seconds_per_stage: dict[str, float]
    map_load_seconds: float

    def row(self) -> ReportRow:
        return ReportRow(f"{self.query_set.label} [{self.recipe}]", self.evaluation,
                         self.seconds_per_query)


def recipe_path(name: str) -> Path:
    path = Path(name)
    return path if path.is_file() else RECIPES / f"{name.removesuffix('.yaml')}.yaml"


def load_recipes(names: list[str], overrides: list[str] = ()) -> list[Recipe]:
    return [load_recipe(recipe_path(name), list(overrides)) for name in names]


def build_scene_map(recipe: Recipe, mapping_dir: Path, out: Path) -> Path:
    """The map of a scene, without the feature cache so timings include extraction."""
    build_map(recipe, mapping_dir, out, None, show_progress=False)
    return out


def localize_with(recipe: Recipe, map_dir: Path, query_set: QuerySet, out: Path,
                  thresholds: list[tuple[float, float]]) -> RecipeRun:
    run = localize_session(recipe, map_dir, query_set.query_dir, out, show_progress=False)
    names = {image.key: image.name for image in run.session.images}
    evaluation = evaluate(run.estimates, read_trajectories(query_set.ground_truth), names,
                          thresholds)
    records = json.loads((out / QUERY_RECORDS).read_text())
    return RecipeRun(recipe.name, query_set, evaluation, records, run.seconds_per_query,
                     run.stage_seconds(), run.map_load_seconds)


def truth_by_name(query_set: QuerySet) -> dict[str, Pose]:
    """Ground-truth poses keyed by image name."""
    session = read_session(query_set.query_dir, require_poses=False)
    truth = read_trajectories(query_set.ground_truth)
    return {image.name: truth[image.key] for image in session.images if image.key in truth}


def record_pose(record: dict[str, Any], prefix: str = "") -> Pose | None:
    fields = record if not prefix else record[prefix]
    if fields["qvec_wxyz"] is None:
        return None
    return Pose.from_quaternion(np.array(fields["qvec_wxyz"]), np.array(fields["tvec"]))


def pose_errors(pose: Pose | None, truth: Pose) -> tuple[float, float]:
    if pose is None:
        return float("inf"), float("inf")
    return position_error(pose, truth), rotation_error_deg(pose, truth)


def print_runs(runs: list[RecipeRun], stages: list[str]) -> None:
    """The paper's table rows, then seconds per stage."""
    print(format_table([run.row() for run in runs]))
    print()
    label_width = max(26, *(len(run.row().label) for run in runs)) if runs else 26
    print(f"{'seconds per query':<{label_width}}" + "".join(f"{s:>12}" for s in stages))
    for run in runs:
        print(f"{run.row().label:<{label_width}}"
              + "".join(f"{run.seconds_per_stage.get(s, 0.0):>12.3f}" for s in stages))


def alternate_trees(scenes: list[str], baseline: Path | None,
                    run: Callable[[Path, str], dict[str, Any]]
                    ) -> tuple[dict[str, Path], dict[str, dict[str, Any]]]:
    """``run(tree, scene)`` for this tree and ``baseline`` (another source tree, if given),
    scene by scene alternately, so that both meet the same machine: the trees by label, and
    {label: {scene: result}}."""
    trees = {"this": REPO, **({"baseline": baseline.resolve()} if baseline else {})}
    results: dict[str, dict[str, Any]] = {name: {} for name in trees}
    for scene in scenes:
        for name, tree in trees.items():
            print(f"{name}: {scene} ...", flush=True)
            results[name][scene] = run(tree, scene)
    return trees, results


def comparison_parser(doc: str, scenes: list[str], repeats: int,
                      results: Path) -> argparse.ArgumentParser:
    """The arguments every before/after script takes (``compare_trees``): ``--scenes``,
    ``--repeats``, ``--baseline`` (another source tree, run alike) and ``--json``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=scenes)
    parser.add_argument("--repeats", type=int, default=repeats)
    parser.add_argument("--baseline", type=Path, help="another source tree, run alike")
    parser.add_argument("--json", type=Path, default=results)
    return parser


def compare_trees(args: argparse.Namespace, run: Callable[[Path, str], dict[str, Any]],
                  show: Callable[[dict[str, dict[str, Any]]], None],
                  settings: dict[str, Any]) -> None:
    """``run(tree, scene)`` on this tree and ``args.baseline`` alternately
    (``alternate_trees``), ``show`` the results, and write them to ``args.json`` with the
    script's ``settings``, the repeats and the trees."""
    trees, results = alternate_trees(args.scenes, args.baseline, run)
    show(results)
    write_results(args.json, {**settings, "repeats": args.repeats,
                              "trees": {name: str(tree) for name, tree in trees.items()},
                              "results": results})


def write_results(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"rlocs_version": __version__,
                                "machine": platform.processor() or platform.machine(),
                                **payload}, indent=2, allow_nan=False))
    print(f"\nwritten {path}")


def run_json(run: RecipeRun) -> dict[str, Any]:
    evaluation = run.evaluation.to_json()  # null errors for queries without a pose
    return {"recipe": run.recipe, "query_set": run.query_set.label, **evaluation,
            "seconds_per_query": run.seconds_per_query,
            "seconds_per_stage": run.seconds_per_stage,
            "map_load_seconds": run.map_load_seconds}
