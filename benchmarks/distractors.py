"""Place recognition with distractors: every scene in one map, the others as distractors.

The Strecha scenes and the synthetic street (SyntheticSceneConfig(seed=0)) are combined into
one dataset as benchmarks/make_distractor_map.py does (scenes 1 km apart, image names prefixed
with the scene label), mapped once with the first recipe, and every query set of every scene
is localized by each recipe against the whole map. Reported per recipe and query set:
retrieval precision@1 and @K (K = the recipe's retrieval_top_k; a retrieved map image is right
when it is of the query's scene), precision@1 after re-ranking (recipes that re-rank), the
share of queries localized in the right scene (position error below 100 m), recall at the
paper's and at finer thresholds, medians and seconds per stage; then every failed or
wrong-scene query with its candidates (scene, inliers, cluster).

    .venv/bin/python benchmarks/distractors.py [--recipes coarse-pooled coarse-full ...]
        [--scenes synthetic fountain-P11 ...] [--json benchmarks/results/distractors.json]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from bench_common import (
    FINE_THRESHOLDS,
    PAPER_THRESHOLDS,
    STRECHA_SCENES,
    QuerySet,
    RecipeRun,
    build_scene_map,
    load_recipes,
    localize_with,
    print_runs,
    run_json,
    write_results,
)
from make_distractor_map import scene_parts

from rlocs_core.config.recipe import Recipe
from rlocs_core.datasets import CombinedDataset, combine_scenes
from rlocs_core.datasets.night import NIGHT_PRESETS, make_night_session
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

STAGES = ["extraction", "retrieval", "matching", "pose", "refinement", "total"]
SPACING_M = 1000.0
# A pose this far from the truth is in another scene (scenes are SPACING_M apart).
RIGHT_SCENE_M = 100.0
# The label scene_parts gives the synthetic street; --scenes calls it "synthetic".
STREET_LABEL = "synthetic-street"


def combined_dataset(scenes: list[str], workdir: Path) -> CombinedDataset:
    """The chosen scenes in one dataset under ``workdir``; its images link into ``workdir``."""
    street = workdir / "street"
    if "synthetic" in scenes:
        generate_scene(street, SyntheticSceneConfig(seed=0))
    wanted = {STREET_LABEL if scene == "synthetic" else scene for scene in scenes}
    parts = [part for part in scene_parts(street) if part.label in wanted]
    if not parts:
        raise SystemExit(f"none of the scenes {scenes} is available")
    return combine_scenes(parts, workdir / "combined", SPACING_M)


def query_sets(dataset: CombinedDataset, workdir: Path) -> list[QuerySet]:
    """Per (scene, query session): the queries as they are (``scene/session``) and made
    night-like at the ``dark`` preset (``scene/session/dark``), where fewer keypoints
    survive and a distractor scene has a better chance to win."""
    sets = []
    for (scene, session), paths in dataset.queries.items():
        day = QuerySet(f"{scene}/{session}", paths.query_dir, paths.ground_truth)
        dark = make_night_session(paths.query_dir, workdir / "dark" / scene / session,
                                  NIGHT_PRESETS["dark"])
        sets += [day, QuerySet(f"{day.label}/dark", dark, paths.ground_truth)]
    return sets


def scene_of(name: str) -> str:
    """The scene of a combined image name or query set label: its first path component."""
    return name.split("/", 1)[0]


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def retrieval_figures(run: RecipeRun, recipe: Recipe) -> dict[str, Any]:
    """Retrieval precision@1, @K and after re-ranking, and the right-scene share of poses.

    Precision after re-ranking only for a recipe that re-ranks: without re-ranking the records'
    ``reranked`` list is the retrieval order again.
    """
    top_k = recipe.localization.retrieval_top_k
    scene = scene_of(run.query_set.label)

    def right(names: list[str]) -> list[bool]:
        return [scene_of(name) == scene for name in names]

    retrieved = [right(record["retrieved"][:top_k]) for record in run.records]
    reranked = [right(record["reranked"][:1])[0] for record in run.records
                if record["reranked"] and recipe.localization.coarse.rerank]
    errors = [q.position_error_m for q in run.evaluation.per_query]
    return {
        "top_k": top_k,
        "precision_at_1": _mean([bool(hits) and hits[0] for hits in retrieved]),
        "precision_at_k": _mean([sum(hits) / top_k for hits in retrieved]),
        "reranked_precision_at_1": _mean(reranked),
        "num_reranked": len(reranked),
        "right_scene": _mean([error < RIGHT_SCENE_M for error in errors]),
        "num_wrong_scene": sum(RIGHT_SCENE_M <= e < np.inf for e in errors),
        "num_failed": sum(not q.localized for q in run.evaluation.per_query),
    }


def problems(run: RecipeRun) -> list[dict[str, Any]]:
    """The failed and wrong-scene queries of a run, with what their records say."""
    errors = {q.name: q.position_error_m for q in run.evaluation.per_query}
    found = []
    for record in run.records:
        error = errors.get(record["name"], np.inf)
        if error < RIGHT_SCENE_M:
            continue
        found.append({
            "name": record["name"], "failure": record["failure"],
            "position_error_m": float(error) if np.isfinite(error) else None,
            "candidates": [{key: c[key] for key in ("name", "similarity", "num_matches",
                                                    "num_inliers", "verified", "cluster")}
                           for c in record["candidates"]],
            "winning_cluster": record["winning_cluster"], "reranked": record["reranked"],
            "num_inliers": record["num_inliers"],
        })
    return found


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def print_retrieval(runs: list[RecipeRun], figures: list[dict[str, Any]]) -> None:
    """The second table: retrieval precision and the share of right-scene poses."""
    width = max(26, *(len(run.row().label) for run in runs))
    print(f"\n{'retrieval / scene (%)':<{width}}  {'K':>2}  {'P@1':>6}  {'P@K':>6}  "
          f"{'rerank P@1':>10}  {'right scene':>11}  {'wrong':>5}  {'failed':>6}")
    for run, f in zip(runs, figures, strict=True):
        rerank = (f"{_percent(f['reranked_precision_at_1'])} ({f['num_reranked']})"
                  if f["num_reranked"] else "-")
        print(f"{run.row().label:<{width}}  {f['top_k']:>2}  {_percent(f['precision_at_1']):>6}  "
              f"{_percent(f['precision_at_k']):>6}  {rerank:>10}  "
              f"{_percent(f['right_scene']):>11}  {f['num_wrong_scene']:>5}  "
              f"{f['num_failed']:>6}")


def print_problems(runs: list[RecipeRun], found: list[list[dict[str, Any]]]) -> None:
    """Every failed or wrong-scene query: its failure, error and candidates."""
    print("\nfailed or wrong-scene queries "
          "(candidate: scene/image inliers, v = verified, c = cluster)")
    if not any(found):
        print("  none")
    for run, problem_list in zip(runs, found, strict=True):
        for p in problem_list:
            error = "-" if p["position_error_m"] is None else f"{p['position_error_m']:.1f} m"
            candidates = ", ".join(
                f"{c['name']} {c['num_inliers']}{' v' if c['verified'] else ''} c{c['cluster']}"
                for c in p["candidates"])
            print(f"  [{run.recipe}] {p['name']}: {p['failure'] or 'wrong scene'}, error "
                  f"{error}, inliers {p['num_inliers']}, cluster {p['winning_cluster']}; "
                  f"{candidates}; reranked {p['reranked'] or '-'}")


def run_all(recipes: list[Recipe], scenes: list[str], workdir: Path) -> list[RecipeRun]:
    """One map of the combined mapping session (first recipe), every recipe on every set."""
    dataset = combined_dataset(scenes, workdir)
    print(f"combined {', '.join(dataset.offsets)}: mapping with {recipes[0].name}")
    map_dir = build_scene_map(recipes[0], dataset.mapping_dir, workdir / "map")
    return [localize_with(recipe, map_dir, query_set,
                          workdir / "runs" / recipe.name / query_set.label,
                          PAPER_THRESHOLDS + FINE_THRESHOLDS)
            for recipe in recipes for query_set in query_sets(dataset, workdir)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+",
                        default=["coarse-pooled", "coarse-dbscan", "coarse-full", "oc-geometric"])
    parser.add_argument("--scenes", nargs="+", default=["synthetic", *STRECHA_SCENES],
                        choices=["synthetic", *STRECHA_SCENES])
    parser.add_argument("--json", type=Path,
                        default=Path(__file__).parent / "results" / "distractors.json")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override every recipe, e.g. "
                        "localization.retrieval_top_k=5")
    args = parser.parse_args()
    recipes = load_recipes(args.recipes, args.overrides)
    by_name = {recipe.name: recipe for recipe in recipes}
    with tempfile.TemporaryDirectory(prefix="rlocs-distractors-") as tmp:
        runs = run_all(recipes, args.scenes, Path(tmp))
    figures = [retrieval_figures(run, by_name[run.recipe]) for run in runs]
    found = [problems(run) for run in runs]
    print(f"recipes {', '.join(args.recipes)}; map built with {args.recipes[0]}")
    print_runs(runs, STAGES)
    print_retrieval(runs, figures)
    print_problems(runs, found)
    write_results(args.json, {"recipes": args.recipes, "overrides": args.overrides,
                              "scenes": args.scenes,
                              "spacing_m": SPACING_M, "right_scene_m": RIGHT_SCENE_M,
                              "results": [{**run_json(run), **f, "problems": p} for run, f, p
                                          in zip(runs, figures, found, strict=True)]})


if __name__ == "__main__":
    main()
