"""City-scale test data: many distinct synthetic streets combined into 1k- and 5k-image datasets.

    .venv/bin/python benchmarks/make_large_map.py OUT [--streets 50] [--images 100] [--jobs 2]

Street ``i`` is ``SyntheticSceneConfig(seed=1000 + i, num_mapping=IMAGES)`` with one day and
one night query; every street has its own facades and textures, so retrieval has to tell them
apart. ``OUT/streets/street-NNN`` keeps each street (rendered once: a street present is whole,
so an interrupted run resumes with the next one). ``OUT/city-Nk`` combines the first
``N * 1000 / IMAGES`` streets, ``--spacing`` metres apart, for N in ``--sizes``.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from rlocs_core.datasets import SceneParts, combine_scenes
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

QUERY_SESSIONS = ("query_day", "query_night")
FIRST_SEED = 1000


def street_config(index: int, images: int) -> SyntheticSceneConfig:
    return SyntheticSceneConfig(seed=FIRST_SEED + index, num_mapping=images, num_query_day=1,
                                num_query_night=1, supersample=1)


def render_street(root: Path, index: int, images: int) -> Path:
    """The street's directory, rendered unless already there (generate_scene is atomic)."""
    street = root / "streets" / f"street-{index:03d}"
    if not (street / "scene.json").is_file():
        generate_scene(street, street_config(index, images))
    return street


def street_parts(street: Path) -> SceneParts:
    queries = [(q, street / q, street / "ground_truth" / q / "trajectories.txt")
               for q in QUERY_SESSIONS]
    return SceneParts(street.name, street / "mapping", queries)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="directory for the streets and combined datasets")
    parser.add_argument("--streets", type=int, default=50, help="streets to render")
    parser.add_argument("--images", type=int, default=100, help="mapping images per street")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 5],
                        help="combined dataset sizes in thousands of mapping images")
    parser.add_argument("--spacing", type=float, default=200.0, help="metres between streets")
    parser.add_argument("--jobs", type=int, default=2, help="streets rendered at once")
    args = parser.parse_args()
    start = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(render_street, args.out, i, args.images)
                   for i in range(args.streets)]
        streets = []
        for count, future in enumerate(futures, 1):
            streets.append(future.result())
            print(f"\rstreets rendered: {count}/{args.streets}", end="", flush=True)
    print(f"\nrendered in {time.perf_counter() - start:.0f} s")
    for size in args.sizes:
        wanted = size * 1000 // args.images
        if wanted > len(streets):
            raise SystemExit(f"--sizes {size}: needs {wanted} streets of {args.images} images, "
                             f"only {len(streets)} rendered; raise --streets")
        out = args.out / f"city-{size}k"
        if not (out / "combined.json").is_file():
            combine_scenes([street_parts(s) for s in streets[:wanted]], out, args.spacing)
        print(f"{out}: {wanted} streets, {wanted * args.images} mapping images")


if __name__ == "__main__":
    main()
