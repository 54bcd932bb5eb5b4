"""The machine's speed now: a fixed reference to print beside a timing, so that the suite's
or a benchmark's seconds are compared only with runs of a machine as fast.

Two workloads, each on one thread: a 3 M-step pure-Python loop (the interpreter's speed)
and three OpenCV SIFT passes over a seeded 1536x1024 noise image (a query's dominant
native cost). On the idle 2-core development machine, 2026-12-25 15:40 UTC: 0.31 s and
2.1-2.2 s; within that day its speed moved by up to 1.5x (docs/benchmarks.md, "Demo and test
suite").

    .venv/bin/python benchmarks/machine_speed.py [--repeats 3]

Prints the fastest of ``--repeats`` runs of each and writes results/machine_speed.json.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from bench_common import write_results

RESULTS = Path(__file__).resolve().parent / "results" / "machine_speed.json"
LOOP_STEPS = 3_000_000
SIFT_PASSES = 3


def python_loop() -> None:
    total = 0
    for step in range(LOOP_STEPS):
        total += step * step


def sift_passes(image: np.ndarray) -> Callable[[], None]:
    sift = cv2.SIFT_create(4096)

    def passes() -> None:
        for _ in range(SIFT_PASSES):
            sift.detectAndCompute(image, None)
    return passes


def fastest(work: Callable[[], None], repeats: int) -> float:
    """The least wall time of ``repeats`` runs: the others were slowed by something else."""
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        seconds.append(time.perf_counter() - start)
    return min(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    image = (np.random.default_rng(0).random((1024, 1536)) * 255).astype(np.uint8)
    loop = fastest(python_loop, args.repeats)
    sift = fastest(sift_passes(image), args.repeats)
    print(f"python loop ({LOOP_STEPS:,} steps)  {loop:.3f} s")
    print(f"SIFT x{SIFT_PASSES} (1536x1024)        {sift:.3f} s")
    write_results(RESULTS, {"time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                            "python_loop_s": loop, "sift_passes_s": sift,
                            "repeats": args.repeats})


if __name__ == "__main__":
    main()
