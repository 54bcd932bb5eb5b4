"""Localize a whole query session and write its results (atomically).

Each finished query is journaled beside the output directory (``OUT.journal.jsonl``), so a
killed run resumes with the queries left; the journal is removed once OUT is complete.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import kapture.io.csv as kcsv
import numpy as np
from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.config.catalog import resolve_recipe_path
from rlocs_core.config.recipe import Recipe, snapshot_to_yaml
from rlocs_core.config.settings import SequenceSettings
from rlocs_core.errors import InputError
from rlocs_core.execution.executor import Executor
from rlocs_core.execution.journal import Journal
from rlocs_core.execution.outputs import (
    OutputKind,
    atomic_directory,
    check_output_directory,
    write_json,
    write_text,
)
from rlocs_core.execution.tasks import Task
from rlocs_core.geometry import Pose
from rlocs_core.io.intrinsics import camera_json
from rlocs_core.io.sessions import (
    RecordKey,
    Session,
    SessionImage,
    read_rigs,
    read_session,
    trajectories_to_kapture,
)
from rlocs_core.localization import Failure, Localizer, QueryResult
from rlocs_core.localization.prior import PositionPrior, session_priors
from rlocs_core.localization.rig import RigLocalizer, rig_frames
from rlocs_core.localization.sequence import SequenceLocalizer
from rlocs_core.maps.storage import RECIPE_SNAPSHOT, load_map
from rlocs_core.registry.digests import json_digest, source_digest
from rlocs_core.registry.discovery import Registry, default_registry
from rlocs_core.registry.recipes import load_recipe, recipe_snapshot

TRAJECTORIES = "trajectories.txt"
LTVL_RESULTS = "results_ltvl.txt"
LTVL_CAMERAS = "results_ltvl_cameras.txt"  # the camera of each pose of LTVL_RESULTS
QUERY_RECORDS = "queries.json"
SUMMARY = "localization.json"
JOURNAL_SUFFIX = ".journal.jsonl"


def localization_recipe(map_dir: Path, recipe: Path | None,
                        overrides: list[str] | tuple[str, ...] = ()) -> Recipe:
    """The recipe given (a path or a shipped name), else the one that built the map (its
    snapshot in ``rlocs/recipe.yaml``)."""
    if recipe is not None:
        return load_recipe(resolve_recipe_path(recipe), overrides)
    snapshot = Path(map_dir) / RECIPE_SNAPSHOT
    if not snapshot.is_file():
        raise InputError(f"--map {map_dir}: it has no {RECIPE_SNAPSHOT} to localize with, so it "
                         "is not a map made by `rlocs map`; check the path, or give a recipe")
    return load_recipe(snapshot, overrides)


@dataclass(frozen=True, eq=False)
class RecordedQuery:
    """A query finished by an earlier, interrupted run: its ``queries.json`` record and its
    pose, exactly as they were computed (the timings too)."""

    record: dict[str, Any]
    cam_from_world: Pose | None

    @property
    def name(self) -> str:
        return self.record["name"]

    @property
    def localized(self) -> bool:
        return self.cam_from_world is not None

    @property
    def failure(self) -> Failure | None:
        failure = self.record["failure"]
        return None if failure is None else Failure(failure)

    @property
    def seconds(self) -> dict[str, float]:
        return self.record["seconds"]

    def to_json(self) -> dict[str, Any]:
        return self.record


@dataclass(eq=False)
class LocalizationRun:
    """``results`` in session order: a ``QueryResult`` for each query localized by this
    call, a ``RecordedQuery`` for each one taken from the journal of an interrupted run."""

    session: Session
    results: list[QueryResult | RecordedQuery]
    map_load_seconds: float
    num_resumed: int = 0
    #: wall-clock seconds of the queries localized by this call, all together: below the sum
    #: of their ``seconds`` where ``execution.workers`` localizes several at once
    wall_seconds: float = 0.0

    @property
    def estimates(self) -> dict[RecordKey, Pose]:
        return {
            image.key: result.cam_from_world
            for image, result in zip(self.session.images, self.results, strict=True)
            if result.cam_from_world is not None
        }

    @property
    def seconds_per_query(self) -> float:
        """Mean seconds of one query, from its start to its answer (its latency)."""
        return sum(r.seconds["total"] for r in self.results) / max(len(self.results), 1)

    @property
    def wall_seconds_per_query(self) -> float:
        """Wall-clock seconds per query localized by this call (the session's throughput)."""
        return self.wall_seconds / max(len(self.results) - self.num_resumed, 1)

    def stage_seconds(self) -> dict[str, float]:
        """Mean seconds per query of each stage (0 for a query that skipped it)."""
        stages = list(dict.fromkeys(s for r in self.results for s in r.seconds))
        return {s: sum(r.seconds.get(s, 0.0) for r in self.results) / len(self.results)
                for s in stages}


class QueryLocalization(Task[SessionImage, QueryResult]):
    """One query image against the map, with its position prior where the session has one
    (``priors``, by image name); a Ray worker loads the map and builds its plugins once,
    from the recipe."""

    prepared = ("localizer",)

    def __init__(self, recipe: Recipe, map_dir: Path, registry: Registry,
                 localizer: Localizer | None = None,
                 priors: dict[str, PositionPrior] | None = None) -> None:
        self.recipe = recipe
        self.map_dir = map_dir
        self.registry = registry
        self.localizer = localizer
        self.priors = priors or {}

    def prepare(self) -> None:
        if self.localizer is None:
            self.localizer = Localizer(load_map(self.map_dir), self.recipe, self.registry)

    def run(self, image: SessionImage) -> QueryResult:
        return self.localizer.localize_file(image, self.priors.get(image.name))

    def replica(self) -> QueryLocalization:
        """For another thread: a localizer of its own plugins (``Localizer.replica``) on the
        same loaded map, rather than the map loaded again."""
        localizer = None if self.localizer is None else self.localizer.replica()
        return QueryLocalization(self.recipe, self.map_dir, self.registry, localizer,
                                 self.priors)


class RigFrameLocalization(QueryLocalization):
    """The images of one rig frame (``rig_frames``) against the map, jointly
    (``RigLocalizer``); an image of no rig alone."""

    def __init__(self, recipe: Recipe, map_dir: Path, registry: Registry,
                 localizer: Localizer | None, priors: dict[str, PositionPrior],
                 rigs: dict[str, tuple[str, Pose]]) -> None:
        super().__init__(recipe, map_dir, registry, localizer, priors)
        self.rigs = rigs

    def run(self, frame: list[SessionImage]) -> list[QueryResult]:
        return RigLocalizer(self.localizer, self.rigs, self.recipe.localization.rig
                            ).localize_frame(frame, self.priors)

    def replica(self) -> RigFrameLocalization:
        copy = super().replica()
        return RigFrameLocalization(self.recipe, self.map_dir, self.registry, copy.localizer,
                                    self.priors, self.rigs)


def localize_session(
    recipe: Recipe, map_dir: Path, query_dir: Path, out_dir: Path,
    registry: Registry | None = None, show_progress: bool = True,
    feature_cache: Path | None = None, recorded_map: Path | None = None,
) -> LocalizationRun:
    """Localize every image of ``query_dir`` against the map; write results to ``out_dir``.

    Queries journaled by an interrupted run with the same recipe, map and query images are
    taken from the journal; only the others are localized. ``feature_cache``: the feature
    cache root the queries' features are read from and stored in (``Localizer.
    use_feature_cache``; threads share it, a Ray worker extracts). ``recorded_map``: the
    map's path that localization.json records, where ``map_dir`` is a staging directory
    (`rlocs run`'s, renamed when the run is complete); default ``map_dir``."""
    registry = registry or default_registry()
    inputs = [Path(map_dir), Path(query_dir)]
    # Before the work, not after.
    out_dir = check_output_directory(out_dir, inputs, kind=OutputKind.LOCALIZATION)
    session = read_session(Path(query_dir), require_poses=False, allow_unknown_cameras=True)
    start = time.perf_counter()
    localizer = Localizer(load_map(Path(map_dir)), recipe, registry)
    localizer.use_feature_cache(feature_cache)
    map_load_seconds = time.perf_counter() - start
    journal = Journal(journal_path(out_dir), run_digest(recipe, registry, localizer,
                                                               Path(map_dir)))
    results = _resumed(journal, session)
    left = [index for index, result in enumerate(results) if result is None]
    if len(left) < len(results) and show_progress:
        print(f"rlocs: resuming from {journal.path}: {len(results) - len(left)} of "
              f"{len(results)} queries done, {len(left)} left", file=sys.stderr)
    clock = time.perf_counter()
    priors = session_priors(session, localizer.map, recipe.localization.prior)
    images = [session.images[i] for i in left]
    rigs = read_rigs(session.root) if recipe.localization.rig.enabled else {}
    executor = Executor.from_settings(recipe.execution, show_progress)
    if recipe.localization.sequence.enabled:
        found = _localize_sequences(localizer, recipe.localization.sequence, images, priors,
                                    show_progress)
    elif rigs:
        frames = rig_frames(images, rigs)
        task = RigFrameLocalization(recipe, Path(map_dir).resolve(), registry, localizer,
                                    priors, rigs)
        found = _by_image(executor.map_unordered(task, frames, "frames"), frames, images)
    else:
        task = QueryLocalization(recipe, Path(map_dir).resolve(), registry, localizer, priors)
        found = executor.map_unordered(task, images, "queries", done=len(results) - len(left))
    for position, result in found:
        image = session.images[left[position]]
        journal.append(image.name, _journal_payload(image, result))
        results[left[position]] = result
    run = LocalizationRun(session, results, map_load_seconds, len(results) - len(left),
                          time.perf_counter() - clock)
    with atomic_directory(out_dir, inputs, kind=OutputKind.LOCALIZATION) as staging:
        write_results(run, staging, recipe_snapshot(recipe, registry),
                      Path(recorded_map or map_dir))
    journal.remove()
    return run


def _by_image(found: Iterator[tuple[int, list[QueryResult]]], frames: list[list[SessionImage]],
              images: list[SessionImage]) -> Iterator[tuple[int, QueryResult]]:
    """(position in ``images``, result) of each image of the frames as they finish."""
    positions = {id(image): position for position, image in enumerate(images)}
    for frame, results in found:
        for image, result in zip(frames[frame], results, strict=True):
            yield positions[id(image)], result


def _localize_sequences(localizer: Localizer, settings: SequenceSettings,
                        images: list[SessionImage], priors: dict[str, PositionPrior],
                        show_progress: bool) -> Iterator[tuple[int, QueryResult]]:
    """Each camera's images (or all, ``streams: session``) as one sequence in timestamp order
    (``SequenceLocalizer``), in this process: a frame waits for the one before it; a frame
    localized in full takes its prior. Yields (position in ``images``, result) as
    ``Executor.map_unordered`` does."""
    streams: dict[str, list[int]] = {}
    for position in sorted(range(len(images)), key=lambda p: images[p].key[0]):
        stream = images[position].key[1] if settings.streams == "sensor" else ""
        streams.setdefault(stream, []).append(position)
    with tqdm(total=len(images), desc="frames", unit="frame", leave=False,
              disable=not show_progress) as progress:
        for positions in streams.values():
            sequence = SequenceLocalizer(localizer, settings)
            for position in positions:
                image = images[position]
                yield position, sequence.localize_file(image, priors.get(image.name))
                progress.update()


def journal_path(out_dir: Path) -> Path:
    """Where the queries finished for ``out_dir`` are journaled until it is complete."""
    return out_dir.parent / f"{out_dir.name}{JOURNAL_SUFFIX}"


def run_digest(recipe: Recipe, registry: Registry, localizer: Localizer, map_dir: Path) -> str:
    """What the results depend on: the recipe and plugin versions (not ``execution``: the
    backend changes no result), each plugin's source, and every file of the map."""
    snapshot = recipe_snapshot(recipe, registry)
    snapshot.pop("execution", None)
    components = localizer.components
    plugins = [components.local_feature, components.matcher, components.global_descriptor,
               components.first_global_descriptor, components.pose_solver, components.segmenter,
               *components.observation_filters]
    if localizer.learned is not None:
        plugins += [localizer.learned.components.local_feature,
                    localizer.learned.components.matcher]
    sources = sorted(str(source_digest(type(p))) for p in plugins if p is not None)
    files = sorted((str(path.relative_to(map_dir)), path.stat().st_size, path.stat().st_mtime_ns)
                   for path in Path(map_dir).rglob("*") if path.is_file())
    return json_digest({"recipe": snapshot, "sources": sources, "map": files})


def _query_digest(image: SessionImage) -> str:
    """The query image file (path, size, modification time) and its camera."""
    stat = image.path.stat()
    return json_digest([image.name, str(image.path.resolve()), stat.st_size, stat.st_mtime_ns,
                   image.camera.model, image.camera.width, image.camera.height,
                   list(image.camera.params)])


def _journal_payload(image: SessionImage, result: QueryResult) -> dict[str, Any]:
    pose = result.cam_from_world
    return {"query": _query_digest(image), "record": result.to_json(),
            "pose": None if pose is None else {"rotation": pose.rotation.tolist(),
                                               "translation": pose.translation.tolist()}}


def _resumed(journal: Journal, session: Session) -> list[RecordedQuery | None]:
    """The journaled result of each query of ``session`` (None where there is none, or where
    the query image changed since)."""
    entries = journal.load()
    results: list[RecordedQuery | None] = []
    for image in session.images:
        entry = entries.get(image.name)
        if entry is None or entry["query"] != _query_digest(image):
            results.append(None)
            continue
        pose = entry["pose"]
        results.append(RecordedQuery(entry["record"], None if pose is None else Pose(
            np.array(pose["rotation"], dtype=np.float64),
            np.array(pose["translation"], dtype=np.float64))))
    return results


def ltvl_cameras(run: LocalizationRun) -> str:
    """``name MODEL width height params...`` for each localized query, in the order of
    ``results_ltvl.txt``: the session's camera, or the one scaled or estimated for it."""
    lines = ["# name, then the COLMAP camera its pose in results_ltvl.txt is for: "
             "MODEL WIDTH HEIGHT PARAMS..."]
    for image, result in zip(run.session.images, run.results, strict=True):
        if result.cam_from_world is None:
            continue
        intrinsics = result.to_json().get("intrinsics")  # absent from older journals
        camera = (camera_json(image.camera) if intrinsics is None or intrinsics["camera"] is None
                  else intrinsics["camera"])
        lines.append(" ".join([result.name, camera["model"], str(camera["width"]),
                               str(camera["height"]), *(repr(float(v)) for v in camera["params"])]))
    return "\n".join(lines) + "\n"


def write_results(run: LocalizationRun, out: Path, snapshot: dict[str, Any], map_dir: Path):
    kcsv.trajectories_to_file(str(out / TRAJECTORIES), trajectories_to_kapture(run.estimates))
    lines = []
    for result in run.results:
        if result.cam_from_world is not None:
            q, t = result.cam_from_world.quaternion, result.cam_from_world.translation
            lines.append(" ".join([result.name, *(f"{v:.10f}" for v in (*q, *t))]))
    write_text(out / LTVL_RESULTS, "\n".join(lines) + ("\n" if lines else ""))
    write_text(out / LTVL_CAMERAS, ltvl_cameras(run))
    write_json(out / QUERY_RECORDS, [r.to_json() for r in run.results])
    write_text(out / "recipe.yaml", snapshot_to_yaml(snapshot))
    write_json(out / SUMMARY, {
        "rlocs_version": __version__,
        "map": str(map_dir.resolve()),
        "query_session": str(run.session.root.resolve()),
        "num_queries": len(run.results),
        "num_localized": sum(r.localized for r in run.results),
        "seconds_per_query": run.seconds_per_query,
        "wall_seconds_per_query": run.wall_seconds_per_query,
        "seconds_per_stage": run.stage_seconds(),
        "map_load_seconds": run.map_load_seconds,
        "versions": snapshot["versions"],
    })
