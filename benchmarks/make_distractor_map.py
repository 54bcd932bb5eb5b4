"""Combine the Strecha scenes and a synthetic street into one map, 1 km apart (distractors).

    .venv/bin/python benchmarks/make_distractor_map.py OUT [--spacing 1000] [--street DIR]

Scenes absent from ../shared are skipped with the reason. The combined map links its images,
so the street (SyntheticSceneConfig(seed=0)) is kept in DIR, default OUT-street, and reused.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rlocs_core.datasets import SceneParts, combine_scenes
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene

STRECHA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "strecha"


def scene_parts(street: Path) -> list[SceneParts]:
    parts = []
    for name in ("fountain-P11", "Herz-Jesus-P8", "entry-P10"):
        root = STRECHA / name
        if not (root / "mapping").is_dir():
            print(f"skipping {name}: {root / 'mapping'} does not exist")
            continue
        truth = root / "ground_truth" / "trajectories.txt"
        parts.append(SceneParts(name, root / "mapping", [("query", root / "query", truth)]))
    queries = [(q, street / q, street / "ground_truth" / q / "trajectories.txt")
               for q in ("query_day", "query_night")]
    return [*parts, SceneParts("synthetic-street", street / "mapping", queries)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="directory of the combined dataset")
    parser.add_argument("--spacing", type=float, default=1000.0, help="metres between scenes")
    parser.add_argument("--street", type=Path, help="synthetic street directory (OUT-street)")
    args = parser.parse_args()
    start = time.perf_counter()
    street = args.street or args.out.with_name(f"{args.out.name}-street")
    if not (street / "scene.json").is_file():  # generate_scene is atomic: present means whole
        generate_scene(street, SyntheticSceneConfig(seed=0))
    dataset = combine_scenes(scene_parts(street), args.out, args.spacing)
    print(f"wrote {dataset.root}: {len(dataset.offsets)} scenes, {len(dataset.queries)} query "
          f"sessions, in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
