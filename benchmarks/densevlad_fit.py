"""DenseVLAD mapping: one pass (``fit_describe``) against the two-pass interface path.

Builds the map of a Strecha scene with the default recipe twice per repeat, alternating:
``densevlad`` (dense SIFT computed once per mapping image, kept until the codebook exists)
and ``densevlad_two_pass``, the same plugin with ``fit_describe`` hidden, so the core takes
the path of plugins written before it: ``fit`` (dense SIFT of every image), then
``describe`` (dense SIFT of every image again). No feature cache: the mapping seconds are
the whole build, as `rlocs map --no-cache`. Also checks the two give the same descriptors,
codebook and pairs.

    .venv/bin/python benchmarks/densevlad_fit.py [--scene fountain-P11] [--repeats 1]
        [--stage-repeats 3] [--threads 1]

CPU seconds (``time.process_time``, all threads) are reported beside wall-clock seconds:
on a shared machine they hardly depend on what else runs.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import types
from pathlib import Path

import cv2
import numpy as np
from bench_common import RECIPES, STRECHA, write_results
from threadpoolctl import threadpool_limits

from rlocs_core.execution.executor import Executor
from rlocs_core.hookspecs import hookimpl
from rlocs_core.interfaces import GlobalDescriptor
from rlocs_core.io.sessions import read_session
from rlocs_core.mapping import build_map
from rlocs_core.mapping.build import _global_descriptors
from rlocs_core.registry.discovery import Registry
from rlocs_core.registry.recipes import load_recipe
from rlocs_plugins.densevlad import DenseVLAD

RESULTS = Path(__file__).resolve().parent / "results" / "densevlad_fit.json"


class TwoPassDenseVLAD(DenseVLAD):
    """DenseVLAD as a plugin written to the interface before ``fit_describe``."""

    name = "densevlad_two_pass"
    fit_describe = GlobalDescriptor.fit_describe  # not offered: the core fits, then describes


def registry_with_two_pass() -> Registry:
    package = types.ModuleType("densevlad_two_pass")

    @hookimpl
    def rlocs_plugin_classes():
        return [TwoPassDenseVLAD]

    package.rlocs_plugin_classes = rlocs_plugin_classes
    return Registry.from_entry_points(extra_modules=(package,))


def build(plugin: str, mapping: Path, out: Path, registry: Registry) -> dict:
    recipe = load_recipe(RECIPES / "default.yaml", [f"global_descriptor.plugin={plugin}"],
                         registry)
    start, cpu = time.perf_counter(), time.process_time()
    scene_map, report = build_map(recipe, mapping, out, None, registry, show_progress=False)
    return {"seconds": time.perf_counter() - start, "cpu_seconds": time.process_time() - cpu,
            "stages": report.seconds,
            "num_pairs": report.num_pairs, "num_points": report.num_points,
            "descriptors": scene_map.global_descriptors,
            "centroids": scene_map.global_state["centroids"]}


def descriptor_stage(plugin: str, mapping: Path, registry: Registry) -> dict:
    """Wall-clock and CPU seconds of the mapping step that fits and describes, alone."""
    descriptor = registry.create("global_descriptor", plugin, {"clusters": 64})
    session = read_session(mapping, require_poses=True)
    start, cpu = time.perf_counter(), time.process_time()
    _global_descriptors(session, descriptor, Executor(1, show_progress=False))
    return {"seconds": time.perf_counter() - start, "cpu_seconds": time.process_time() - cpu}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="fountain-P11")
    parser.add_argument("--repeats", type=int, default=1, help="whole map builds per path")
    parser.add_argument("--stage-repeats", type=int, default=3,
                        help="runs of the descriptor step alone per path")
    parser.add_argument("--threads", type=int, default=1, help="OpenMP/BLAS and OpenCV "
                        "threads (1: spinning threads distort timings on a busy machine)")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args()
    cv2.setNumThreads(args.threads)
    threadpool_limits(args.threads)
    mapping = STRECHA / args.scene / "mapping"
    registry = registry_with_two_pass()
    runs: dict[str, list[dict]] = {"densevlad_two_pass": [], "densevlad": []}
    with tempfile.TemporaryDirectory() as work:
        for repeat in range(args.repeats):
            for plugin, found in runs.items():
                found.append(build(plugin, mapping, Path(work) / f"{plugin}-{repeat}", registry))
    stages: dict[str, list[dict]] = {plugin: [] for plugin in runs}
    for _ in range(args.stage_repeats):
        for plugin, found in stages.items():
            found.append(descriptor_stage(plugin, mapping, registry))
    old, new = runs["densevlad_two_pass"][0], runs["densevlad"][0]
    same = {"descriptors_max_abs_difference":
            float(np.abs(old["descriptors"] - new["descriptors"]).max()),
            "same_codebook": bool(np.array_equal(old["centroids"], new["centroids"])),
            "same_pairs_and_points": (old["num_pairs"], old["num_points"])
            == (new["num_pairs"], new["num_points"])}
    rows = {}
    print(f"{args.scene} (best of {args.repeats} builds, {args.stage_repeats} descriptor steps)"
          f"\n{'':<20} {'map s':>8} {'map CPU s':>10} {'step s':>8} {'step CPU s':>11}")
    for plugin, found in runs.items():
        rows[plugin] = {
            "mapping_seconds": min(r["seconds"] for r in found),
            "mapping_cpu_seconds": min(r["cpu_seconds"] for r in found),
            "mapping_global_descriptor_seconds": min(r["stages"]["global_descriptors"]
                                                     for r in found),
            "step_seconds": min(r["seconds"] for r in stages[plugin]),
            "step_cpu_seconds": min(r["cpu_seconds"] for r in stages[plugin]),
            "all_builds": [{k: r[k] for k in ("seconds", "cpu_seconds")} for r in found],
            "all_steps": stages[plugin],
            "num_pairs": found[0]["num_pairs"], "num_points": found[0]["num_points"]}
        row = rows[plugin]
        print(f"{plugin:<20} {row['mapping_seconds']:>8.2f} {row['mapping_cpu_seconds']:>10.2f} "
              f"{row['step_seconds']:>8.2f} {row['step_cpu_seconds']:>11.2f}")
    print(f"same results: {same}")
    write_results(args.json, {"scene": args.scene, "repeats": args.repeats,
                              "stage_repeats": args.stage_repeats, "threads": args.threads,
                              "runs": rows,
                              "agreement": same})


if __name__ == "__main__":
    main()
