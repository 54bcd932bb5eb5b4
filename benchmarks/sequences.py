"""Moving cameras: query frames in walking order, localized frame by frame and as a
sequence (``localization.sequence``) in one run, on the synthetic street's walk (day, night,
and a two-camera rig, each camera its own sequence) and on the pavilion chair's query frames
in path order (midday, sunset, night, against the midday mapping session's map; its export
gives every frame a sensor of its own, so the whole session is one sequence).

Per set and mode it prints recall and precision within (0.25 m, 2°), the frames localized,
seconds per frame and the share of frames tracked, and what the tracked frames cost against
the same frames localized one by one in the same run; for the rig, each camera's recall and
median error, its frames localized jointly (``localization.rig``, the default) and each
camera alone (mode ``alone``). A
forced loss: the day walk again with its middle frame blanked (the lens covered), and how
many frames it took to track again.

    .venv/bin/python benchmarks/sequences.py [--frames 60] [--sets walk pavilion]
        [--street full|small] [--step 0.25] [--json benchmarks/results/sequences.json]

``--street small`` walks the test suite's small street (320x240, ``tests/conftest.py``'s
``small_scene``, ``rlocs_core.synthetic.SMALL_STREET``) instead of the full one: a run of
minutes.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
from bench_common import REPO, QuerySet, build_scene_map, localize_with, write_results

from rlocs_core.evaluation.recall import Evaluation
from rlocs_core.io.sessions import read_session
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.synthetic import SMALL_STREET, SyntheticSceneConfig, generate_scene
from rlocs_core.synthetic.walk import WalkConfig, generate_walk

PAVILION = REPO.parent / "shared" / "datasets" / "pavilion"
THRESHOLD = [(0.25, 2.0)]
SEQUENCE = ["localization.sequence.enabled=true"]
ALONE = ["localization.rig.enabled=false"]


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=60, help="frames of the street walk")
    parser.add_argument("--sets", nargs="+", default=["walk", "pavilion"],
                        choices=["walk", "pavilion"])
    parser.add_argument("--street", choices=["full", "small"], default="full")
    parser.add_argument("--step", type=float, default=0.25, help="metres between frames")
    parser.add_argument("--recipe", default=str(REPO / "recipes" / "default.yaml"))
    parser.add_argument("--json", type=Path,
                        default=REPO / "benchmarks" / "results" / "sequences.json")
    return parser.parse_args()


def walk_sets(work: Path, frames: int, street: str, step_m: float
              ) -> tuple[Path, list[QuerySet]]:
    """The street's mapping session and its walk's query sets."""
    config = SMALL_STREET if street == "small" else SyntheticSceneConfig(seed=0)
    generate_scene(work / "street", config)
    generate_walk(work / "street", config, WalkConfig(num_frames=frames, step_m=step_m))
    return work / "street" / "mapping", [
        QuerySet(f"walk_{kind}", work / "street" / f"walk_{kind}",
                 work / "street" / "ground_truth" / f"walk_{kind}" / "trajectories.txt")
        for kind in ("day", "night", "rig")]


def pavilion_sets() -> tuple[Path, list[QuerySet]]:
    return PAVILION / "chair-midday" / "mapping", [
        QuerySet(f"chair-{light}", PAVILION / f"chair-{light}" / "query",
                 PAVILION / f"chair-{light}" / "ground_truth" / "trajectories.txt")
        for light in ("midday", "sunset", "night")]


def scores(evaluation: Evaluation, names: set[str] | None = None) -> dict[str, float]:
    """Recall and precision within ``THRESHOLD`` over the frames named (all if None)."""
    frames = [q for q in evaluation.per_query if names is None or q.name in names]
    right = sum(q.position_error_m <= THRESHOLD[0][0] and q.rotation_error_deg <= THRESHOLD[0][1]
                for q in frames)
    localized = sum(q.localized for q in frames)
    errors = [q.position_error_m for q in frames if q.localized]
    return {"frames": len(frames), "localized": localized,
            "recall": 100.0 * right / max(len(frames), 1),
            "precision": 100.0 * right / localized if localized else float("nan"),
            "median_position_error_m": float(np.median(errors)) if errors else float("nan")}


def run_set(recipe_path: Path, map_dir: Path, query: QuerySet, out: Path, mode: str) -> dict:
    overrides = SEQUENCE + (["localization.sequence.streams=session"]
                            if query.label.startswith("chair-") else [])
    recipe = load_recipe(recipe_path, {"sequence": overrides, "alone": ALONE}.get(mode, []))
    run = localize_with(recipe, map_dir, query, out, THRESHOLD)
    paths = [record.get("sequence") for record in run.records]
    result = {"set": query.label, "mode": mode, **scores(run.evaluation),
              "seconds_per_frame": run.seconds_per_query,
              "tracked": 100.0 * paths.count("tracked") / len(paths), "paths": paths,
              "names": [record["name"] for record in run.records],
              "frame_seconds": [record["seconds"]["total"] for record in run.records]}
    if query.label == "walk_rig":
        names = [q.name for q in run.evaluation.per_query]
        result["per_camera"] = {
            prefix: scores(run.evaluation, {n for n in names if n.startswith(prefix)})
            for prefix in ("walk_", "right_")}
    return result


def with_blank_frame(query: QuerySet, out: Path) -> tuple[QuerySet, str]:
    """``query`` with its middle frame's image grey (the lens covered); that frame's name."""
    shutil.copytree(query.query_dir, out, symlinks=False)
    images = read_session(out, require_poses=False).images
    middle = images[len(images) // 2]
    cv2.imwrite(str(middle.path), np.full((middle.camera.height, middle.camera.width, 3), 127,
                                          np.uint8))
    return QuerySet(query.label + "-loss", out, query.ground_truth), middle.name


def recovery(result: dict, blank: str) -> int:
    """Frames after the blank one until one is tracked again."""
    after = result["paths"][result["names"].index(blank) + 1:]
    return after.index("tracked") + 1 if "tracked" in after else -1


def tracked_cost(frames: dict, sequence: dict) -> dict[str, float] | None:
    """The seconds of the frames a sequence tracked, against the same frames localized one
    by one in the same run (each record's own ``total``): the done-when's cost ratio."""
    tracked = [name for name, path in zip(sequence["names"], sequence["paths"], strict=True)
               if path == "tracked"]
    if not tracked:
        return None
    alone, as_tracked = mean_seconds(frames, tracked), mean_seconds(sequence, tracked)
    return {"frames": len(tracked), "alone_s": alone, "tracked_s": as_tracked,
            "ratio": as_tracked / alone}


def mean_seconds(result: dict, names: list[str]) -> float:
    """The mean of the frames ``names``'s own seconds in one run."""
    seconds = dict(zip(result["names"], result["frame_seconds"], strict=True))
    return float(np.mean([seconds[name] for name in names]))


def print_result(result: dict) -> None:
    print(f"{result['set']:18s} {result['mode']:8s} {result['localized']:3d}/{result['frames']:<3d}"
          f" recall {result['recall']:5.1f}  precision {result['precision']:5.1f}"
          f"  {result['seconds_per_frame']:.3f} s/frame  tracked {result['tracked']:5.1f}%"
          + (f"  tracked again after {result['recovery']} frame(s)" if "recovery" in result
             else ""))
    if result.get("tracked_cost"):
        cost = result["tracked_cost"]
        print(f"{'':18s} {'cost':8s} its {cost['frames']} tracked frames {cost['tracked_s']:.3f} s"
              f" each, {cost['alone_s']:.3f} s frame by frame ({100 * cost['ratio']:.0f} %)")
    for camera, part in result.get("per_camera", {}).items():
        print(f"{'':18s} {camera:8s} {part['localized']:3d}/{part['frames']:<3d}"
              f" recall {part['recall']:5.1f}  precision {part['precision']:5.1f}"
              f"  median {1000 * part['median_position_error_m']:.1f} mm")


def main() -> None:
    args = parse_args()
    recipe_path = Path(args.recipe)
    results = []
    with tempfile.TemporaryDirectory(prefix="rlocs-sequences-") as tmp:
        work = Path(tmp)
        for name in args.sets:
            mapping, queries = (walk_sets(work, args.frames, args.street, args.step)
                                if name == "walk" else pavilion_sets())
            map_dir = build_scene_map(load_recipe(recipe_path), mapping, work / f"{name}-map")
            for query in queries:
                for mode in ("frames", "sequence") + (("alone",) if query.label == "walk_rig"
                                                      else ()):
                    results.append(run_set(recipe_path, map_dir, query, work / f"{query.label}"
                                           f"-{mode}", mode))
                    if mode == "sequence":
                        results[-1]["tracked_cost"] = tracked_cost(results[-2], results[-1])
                    print_result(results[-1])
            if name == "walk":
                lossy, blank = with_blank_frame(queries[0], work / "walk_day_loss")
                results.append(run_set(recipe_path, map_dir, lossy, work / "loss", "sequence"))
                results[-1]["recovery"] = recovery(results[-1], blank)
                print_result(results[-1])
    write_results(args.json, {"recipe": args.recipe, "frames": args.frames,
                              "street": args.street, "step_m": args.step, "sets": results})


if __name__ == "__main__":
    main()
