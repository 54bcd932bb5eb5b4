"""Localize a whole query session and write its results (atomically)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import kapture.io.csv as kcsv

from rlocs_core import __version__
from rlocs_core.executor import Executor
from rlocs_core.geometry import Pose
from rlocs_core.localization import Localizer, QueryResult
from rlocs_core.outputs import atomic_directory, check_output_directory, write_json, write_text
from rlocs_core.recipe import Recipe, recipe_snapshot, snapshot_to_yaml
from rlocs_core.registry import Registry, default_registry
from rlocs_core.scene_map import load_map
from rlocs_core.sessions import (
    RecordKey,
    Session,
    read_session,
    trajectories_to_kapture,
)

TRAJECTORIES = "trajectories.txt"
LTVL_RESULTS = "results_ltvl.txt"
QUERY_RECORDS = "queries.json"
SUMMARY = "localization.json"


@dataclass
class LocalizationRun:
    session: Session
    results: list[QueryResult]
    map_load_seconds: float

    @property
    def estimates(self) -> dict[RecordKey, Pose]:
        return {
            image.key: result.cam_from_world
            for image, result in zip(self.session.images, self.results, strict=True)
            if result.cam_from_world is not None
        }

    @property
    def seconds_per_query(self) -> float:
        return sum(r.seconds["total"] for r in self.results) / max(len(self.results), 1)

    def stage_seconds(self) -> dict[str, float]:
        """Mean seconds per query of each stage (0 for a query that skipped it)."""
        stages = list(dict.fromkeys(s for r in self.results for s in r.seconds))
        return {s: sum(r.seconds.get(s, 0.0) for r in self.results) / len(self.results)
                for s in stages}


def localize_session(
    recipe: Recipe, map_dir: Path, query_dir: Path, out_dir: Path,
    registry: Registry | None = None, show_progress: bool = True,
) -> LocalizationRun:
    """Localize every image of ``query_dir`` against the map; write results to ``out_dir``."""
    registry = registry or default_registry()
    inputs = [Path(map_dir), Path(query_dir)]
    check_output_directory(out_dir, inputs)  # before the work, not after
    session = read_session(Path(query_dir), require_poses=False)
    start = time.perf_counter()
    localizer = Localizer(load_map(Path(map_dir)), recipe, registry)
    map_load_seconds = time.perf_counter() - start
    executor = Executor(recipe.execution.workers, show_progress)
    results = list(executor.map(localizer.localize_file, session.images, "queries"))
    run = LocalizationRun(session, results, map_load_seconds)
    with atomic_directory(Path(out_dir), inputs) as staging:
        write_results(run, staging, recipe_snapshot(recipe, registry), Path(map_dir))
    return run


def write_results(run: LocalizationRun, out: Path, snapshot: dict[str, Any], map_dir: Path):
    kcsv.trajectories_to_file(str(out / TRAJECTORIES), trajectories_to_kapture(run.estimates))
    lines = []
    for result in run.results:
        if result.cam_from_world is not None:
            q, t = result.cam_from_world.quaternion, result.cam_from_world.translation
            lines.append(" ".join([result.name, *(f"{v:.10f}" for v in (*q, *t))]))
    write_text(out / LTVL_RESULTS, "\n".join(lines) + ("\n" if lines else ""))
    write_json(out / QUERY_RECORDS, [r.to_json() for r in run.results])
    write_text(out / "recipe.yaml", snapshot_to_yaml(snapshot))
    write_json(out / SUMMARY, {
        "rlocs_version": __version__,
        "map": str(map_dir.resolve()),
        "query_session": str(run.session.root.resolve()),
        "num_queries": len(run.results),
        "num_localized": sum(r.localized for r in run.results),
        "seconds_per_query": run.seconds_per_query,
        "seconds_per_stage": run.stage_seconds(),
        "map_load_seconds": run.map_load_seconds,
        "versions": snapshot["versions"],
    })
