"""City-scale maps: load seconds, resident memory and seconds per query at 1k and 5k images.

    .venv/bin/python benchmarks/large_map.py DATA [--sizes 1 5] [--dtypes float32 float16]
        [--modes disk memory] [--workers 2] [--recipe default] [--set KEY=VALUE ...]
        [--variant LABEL KEY=VALUE ... [--variant ...]] [--repeats 1] [--json PATH]

DATA is what ``benchmarks/make_large_map.py DATA`` wrote. Each ``DATA/city-Nk`` is mapped
once with the default recipe (``DATA/maps/city-Nk-DTYPE``, ``mapping.descriptor_dtype``
DTYPE; the mapping's wall seconds and peak memory are kept in ``mapping.json`` beside it).
Then every map is loaded in a fresh process per mode, ``disk`` (the default: features read
on demand) and ``memory`` (``load_map(features_in_memory=True)``), which localizes every day
and night query of the dataset and reports load seconds, resident memory after loading, peak
resident memory, seconds per query and recall at the paper's thresholds. The poses of every
mode and dtype are compared with those of float32 in memory, the reference. ``--recipe``
is the localizing recipe (the maps are always the default's, which ``city`` shares but for the
descriptor dtype); ``--set`` overrides it (e.g. ``localization.retrieval_top_k=20``), not the
maps. Each ``--variant`` is one more set of overrides, localized as a row of its own; with
``--repeats`` N the variants run N times, alternating, so that a machine's load falls on each
alike. A row also reports precision (the share of the returned poses within the first
threshold) and the candidates matched per query (fewer than retrieved with
``localization.coarse.early_stop``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from bench_common import PAPER_THRESHOLDS, pose_errors, write_results

from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.evaluation.recall import evaluate
from rlocs_core.execution.outputs import strict_json, write_json
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.localization.localizer import Localizer
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe

RECIPE = "default"
GIB = 2**30


def map_dir(data: Path, size: int, dtype: str) -> Path:
    return data / "maps" / f"city-{size}k-{dtype}"


def build(data: Path, size: int, dtype: str, workers: int) -> dict[str, Any]:
    """``rlocs map`` in a child process, unless the map exists: its seconds and peak memory."""
    out = map_dir(data, size, dtype)
    record = out.with_name(out.name + ".mapping.json")
    if record.is_file() and (out / "rlocs" / "manifest.json").is_file():
        return json.loads(record.read_text())
    command = [sys.executable, "-m", "rlocs_core.cli.main", "map", RECIPE, "--mapping",
               str(data / f"city-{size}k" / "mapping"), "--out", str(out), "--no-cache",
               "--quiet", "--set", f"mapping.descriptor_dtype={dtype}",
               "--set", f"execution.workers={workers}"]
    print(f"mapping {size}k images, {dtype} descriptors ...", flush=True)
    start = time.perf_counter()
    process = subprocess.Popen(command)
    _, status, usage = os.wait4(process.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"rlocs map failed for {out}")
    result = {"mapping_seconds": time.perf_counter() - start,
              "mapping_peak_rss_gib": usage.ru_maxrss * 1024 / GIB,
              "map_disk_gib": sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / GIB}
    write_json(record, result)
    return result


def query_sets(dataset: Path) -> list[tuple[Path, Path]]:
    layout = json.loads((dataset / "combined.json").read_text())
    return [(dataset / q["query"], dataset / q["ground_truth"])
            for scene in layout["scenes"] for q in scene["queries"]]


def measure(map_root: Path, dataset: Path, mode: str, recipe_name: str,
            overrides: list[str]) -> dict[str, Any]:
    """In this (fresh) process: load the map, localize every query, report."""
    process = psutil.Process()
    start = time.perf_counter()
    scene_map = load_map(map_root, features_in_memory=mode == "memory")
    recipe = load_recipe(resolve_recipe_path(Path(recipe_name)), overrides)
    localizer = Localizer(scene_map, recipe, default_registry())
    _ = localizer.retriever.index  # built on first use; part of being ready to answer
    load_seconds = time.perf_counter() - start
    rss_loaded = process.memory_info().rss / GIB
    seconds, poses, estimates, truth, names, matched = [], {}, {}, {}, {}, []
    for query_dir, ground_truth in query_sets(dataset):
        session = read_session(query_dir, require_poses=False)
        truth.update(read_trajectories(ground_truth))
        for image in session.images:
            clock = time.perf_counter()
            result = localizer.localize_file(image)
            seconds.append(time.perf_counter() - clock)
            matched.append(len(result.candidates))
            names[image.key] = image.name
            if result.cam_from_world is not None:
                estimates[image.key] = result.cam_from_world
                poses[image.name] = result.cam_from_world
    evaluation = evaluate(estimates, truth, names, PAPER_THRESHOLDS)
    return {
        "load_seconds": load_seconds, "rss_after_load_gib": rss_loaded,
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB,
        "seconds_per_query_median": float(np.median(seconds)),
        "seconds_per_query_mean": float(np.mean(seconds)),
        "num_queries": len(seconds), "recall": evaluation.recall,
        "precision": precision(estimates, truth),
        "candidates_matched_mean": float(np.mean(matched)),
        "poses": {name: [*pose.quaternion.tolist(), *pose.translation.tolist()]
                  for name, pose in poses.items()},
    }


def precision(estimates: dict, truth: dict) -> float | None:
    """Percent of the returned poses within the first threshold; None when none is."""
    if not estimates:
        return None
    metres, degrees = PAPER_THRESHOLDS[0]
    right = [position <= metres and rotation <= degrees
             for position, rotation in (pose_errors(pose, truth[key])
                                        for key, pose in estimates.items())]
    return 100.0 * float(np.mean(right))


def run_child(map_root: Path, dataset: Path, mode: str, recipe: str,
              overrides: list[str]) -> dict[str, Any]:
    command = [sys.executable, __file__, "--child", str(map_root), str(dataset), mode, recipe,
               *overrides]
    output = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(output.splitlines()[-1])


def pose_differences(run: dict[str, Any], reference: dict[str, Any]) -> dict[str, float]:
    """The largest position and rotation difference from the reference's poses."""
    from rlocs_core.geometry import Pose

    def pose(values: list[float]) -> Pose:
        return Pose.from_quaternion(np.array(values[:4]), np.array(values[4:]))

    same = set(run["poses"]) == set(reference["poses"])
    errors = [pose_errors(pose(run["poses"][n]), pose(reference["poses"][n]))
              for n in set(run["poses"]) & set(reference["poses"])]
    return {"same_queries_localized": same,
            "max_position_difference_m": max((e[0] for e in errors), default=0.0),
            "max_rotation_difference_deg": max((e[1] for e in errors), default=0.0)}


def print_table(rows: list[dict[str, Any]]) -> None:
    header = (f"{'map':<14}{'mode':<8}{'variant':<12}{'load s':>7}{'RSS GiB':>8}{'peak GiB':>9}"
              f"{'s/q med':>8}{'s/q mean':>9}{'recall':>10}{'prec':>6}{'cands':>6}"
              f"{'max Δ m':>9}")
    print(header)
    for row in rows:
        recall = "/".join(f"{r:.0f}" for r in row["recall"])
        prec = "-" if row["precision"] is None else f"{row['precision']:.0f}"
        print(f"{row['map']:<14}{row['mode']:<8}{row['variant']:<12}{row['load_seconds']:>7.1f}"
              f"{row['rss_after_load_gib']:>8.2f}{row['peak_rss_gib']:>9.2f}"
              f"{row['seconds_per_query_median']:>8.2f}{row['seconds_per_query_mean']:>9.2f}"
              f"{recall:>10}{prec:>6}{row['candidates_matched_mean']:>6.1f}"
              f"{row['max_position_difference_m']:>9.2g}")


def size_rows(args: argparse.Namespace, size: int,
              variants: list[list[str]]) -> list[dict[str, Any]]:
    """Every (dtype, mode, repeat, variant) row of one map size; the variants alternate."""
    dataset = args.data / f"city-{size}k"
    mapping = {dtype: build(args.data, size, dtype, args.workers) for dtype in args.dtypes}
    runs = {(dtype, mode, label, repeat): run_child(
                map_dir(args.data, size, dtype), dataset, mode, args.recipe,
                [*args.overrides, *extra])
            for dtype in args.dtypes for mode in args.modes
            for repeat in range(args.repeats) for label, *extra in variants}
    reference = (runs.get(("float32", "memory", variants[0][0], 0))
                 or next(iter(runs.values())))
    return [{"map": f"{size}k {dtype}", "size_k": size, "dtype": dtype, "mode": mode,
             "variant": label, "repeat": repeat, **mapping[dtype],
             **pose_differences(run, reference),
             **{k: v for k, v in run.items() if k != "poses"}}
            for (dtype, mode, label, repeat), run in runs.items()]


def main() -> None:
    if sys.argv[1:2] == ["--child"]:
        print(strict_json(measure(Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4],
                                 sys.argv[5], sys.argv[6:])))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="what make_large_map.py wrote")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 5])
    parser.add_argument("--dtypes", nargs="+", default=["float32", "float16"])
    parser.add_argument("--modes", nargs="+", default=["disk", "memory"])
    parser.add_argument("--workers", type=int, default=2, help="mapping threads")
    parser.add_argument("--recipe", default=RECIPE, help="the localizing recipe")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a value of the localizing recipe")
    parser.add_argument("--variant", dest="variants", action="append", nargs="+", default=[],
                        metavar="ITEM", help="a row of its own: LABEL, then KEY=VALUE overrides")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each variant")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/large_map.json"))
    args = parser.parse_args()
    variants = args.variants or [["-"]]
    rows = [row for size in args.sizes for row in size_rows(args, size, variants)]
    print_table(rows)
    write_results(args.json, {"recipe": args.recipe, "overrides": args.overrides,
                              "variants": variants, "rows": rows})


if __name__ == "__main__":
    main()
