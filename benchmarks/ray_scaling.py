"""Mapping time against the number of workers, threads and Ray (docs/benchmarks.md).

Renders a synthetic street (or takes ``--mapping``), then builds its map without the feature
cache once per (backend, workers): extraction, global descriptors and pair matching timed
per stage. Ray's local cluster is started once, before the first Ray run, and its start-up
is reported apart; each Ray stage includes starting its actors. With ``--repeats`` the
configurations take turns and each figure is the fastest of its repeats (the least disturbed
by other work on a shared machine); the load average is recorded beside them. Every map is
checked to be identical to the first one.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_common import REPO, write_results

from rlocs_core.mapping import build_map
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

STAGES = ("extraction", "global_descriptors", "matching", "triangulation")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mapping", type=Path, default=None,
                        help="a kapture mapping session (default: a synthetic street)")
    parser.add_argument("--images", type=int, default=16, help="mapping images of the street")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--backends", nargs="+", default=["threads", "ray"])
    parser.add_argument("--repeats", type=int, default=1, help="rounds over all configurations")
    parser.add_argument("--json", type=Path,
                        default=REPO / "benchmarks" / "results" / "ray_scaling.json")
    return parser.parse_args()


def start_ray(workers: int) -> float:
    """Seconds to start the local cluster (token authentication off: a throwaway cluster)."""
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    from rlocs_core.execution.ray_backend import connect

    start = time.perf_counter()
    connect(None, workers)
    return time.perf_counter() - start


def build(mapping: Path, backend: str, workers: int, out: Path) -> dict[str, float]:
    recipe = load_recipe(REPO / "recipes" / "default.yaml",
                         [f"execution.backend={backend}", f"execution.workers={workers}"])
    start = time.perf_counter()
    _, report = build_map(recipe, mapping, out, None, show_progress=False)
    return {**report.seconds, "total": time.perf_counter() - start}


def run_rounds(mapping: Path, args: argparse.Namespace, work: Path) -> list[dict]:
    """One row per (backend, workers): the fastest of its repeats, stage by stage."""
    configurations = [(b, w) for b in args.backends for w in args.workers]
    timings: dict[tuple[str, int], list[dict[str, float]]] = {c: [] for c in configurations}
    identical: dict[tuple[str, int], bool] = {}
    first = work / "map-first"
    for _ in range(args.repeats):
        for backend, workers in configurations:
            out = work / f"map-{backend}-{workers}"
            timings[backend, workers].append(build(mapping, backend, workers, out))
            if not first.exists():
                shutil.copytree(out, first)
            identical[backend, workers] = (identical.get((backend, workers), True)
                                           and same_points(out, first))
    return [{"backend": b, "workers": w, "repeats": timings[b, w],
             "seconds": {s: min(t[s] for t in timings[b, w]) for s in timings[b, w][0]},
             "identical_to_first": identical[b, w]} for b, w in configurations]


def same_points(a: Path, b: Path) -> bool:
    files = ("reconstruction/points3d.txt", "reconstruction/observations.txt")
    return all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def main() -> None:
    args = parse_args()
    work = Path(tempfile.mkdtemp(prefix="rlocs-ray-scaling-"))
    mapping = args.mapping
    if mapping is None:
        generate_scene(work / "scene", SyntheticSceneConfig(seed=0, num_mapping=args.images,
                                                            num_query_day=0,
                                                            num_query_night=0))
        mapping = work / "scene" / "mapping"
    ray_start = start_ray(max(args.workers)) if "ray" in args.backends else None
    load_before = os.getloadavg()
    rows = run_rounds(mapping, args, work)
    print(f"{'backend':<8}{'workers':>8}" + "".join(f"{s[:12]:>14}" for s in (*STAGES, "total"))
          + "  identical")
    for row in rows:
        print(f"{row['backend']:<8}{row['workers']:>8}"
              + "".join(f"{row['seconds'].get(s, np.nan):>14.2f}" for s in (*STAGES, "total"))
              + f"  {row['identical_to_first']}")
    if ray_start is not None:
        print(f"Ray local cluster start-up: {ray_start:.2f} s (not in the rows)")
    print(f"load average (1, 5, 15 min) before {load_before}, after {os.getloadavg()}")
    write_results(args.json, {"mapping": str(mapping), "images": args.images,
                              "cpu_count": os.cpu_count(), "repeats": args.repeats,
                              "load_average_before": load_before,
                              "load_average_after": os.getloadavg(),
                              "ray_start_seconds": ray_start, "runs": rows})
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
