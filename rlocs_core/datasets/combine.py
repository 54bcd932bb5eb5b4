"""Several scenes in one map: a place-recognition benchmark where the other scenes are distractors.

Each scene's poses are exact in its own world frame, and the frames are unrelated, so the scenes
are not aligned but set far apart: scene ``i`` is translated by ``o_i = (i * spacing_m, 0, 0)``.
A camera ``cam_from_world = (R, t)`` becomes ``(R, t - R @ o_i)``: a world point ``X`` of the
scene, now at ``X + o_i``, lands on the same pixel. With 1 km between scenes a query localized in
the wrong scene is off by about a kilometre, so "right scene" can be read from the position
error alone, and every per-scene error stays what it was.

Layout written by :func:`combine_scenes` (kapture 1.1)::

    OUT/mapping/                               every scene's mapping images and poses
    OUT/<label>/<query_label>/                 one query session per original query session
    OUT/ground_truth/<label>/<query_label>/trajectories.txt
    OUT/combined.json                          scenes, sources, offsets and the paths above

Image names gain the scene label as a folder (``fountain-P11/0000.jpg``), sensor ids its
label as a prefix (``fountain-P11_cam_0000``) and timestamps are renumbered over the whole
dataset, so no two records share a name or a (timestamp, sensor id) key. Image files are
symlinked (copied where a link cannot be made), never re-encoded.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import kapture
import kapture.io.csv as kcsv
import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import OutputKind, atomic_directory, write_json
from rlocs_core.geometry import Pose
from rlocs_core.io.names import inside
from rlocs_core.io.sessions import (
    IMAGES_DIR,
    RecordKey,
    Session,
    SessionImage,
    read_session,
    read_trajectories,
    trajectories_to_kapture,
)

MAPPING = "mapping"
GROUND_TRUTH = "ground_truth"
LAYOUT_FILE = "combined.json"


class QueryParts(NamedTuple):
    """One query session of a scene and its ground-truth trajectories file."""

    label: str
    query_dir: Path
    ground_truth: Path


class SceneParts(NamedTuple):
    """A scene to combine: its label, mapping session and query sessions."""

    label: str
    mapping_dir: Path
    queries: list[QueryParts]


@dataclass(frozen=True)
class CombinedQuery:
    """Where one original query session ended up."""

    query_dir: Path
    ground_truth: Path


@dataclass(frozen=True)
class CombinedDataset:
    """The paths of a combined dataset and the world offset of each scene."""

    root: Path
    mapping_dir: Path
    queries: dict[tuple[str, str], CombinedQuery]
    offsets: dict[str, tuple[float, float, float]]


def offset_pose(pose: Pose, offset: np.ndarray) -> Pose:
    """``cam_from_world`` of a camera whose whole scene moved by ``offset`` in world frame."""
    return Pose(pose.rotation, pose.translation - pose.rotation @ np.asarray(offset, float))


@dataclass(eq=False)
class _SessionBuilder:
    """Accumulates one kapture session; timestamps come from a counter shared by all sessions."""

    root: Path
    counter: list[int]
    sensors: kapture.Sensors = field(default_factory=kapture.Sensors)
    records: kapture.RecordsCamera = field(default_factory=kapture.RecordsCamera)
    poses: dict[RecordKey, Pose] = field(default_factory=dict)

    def add(self, label: str, image: SessionImage, pose: Pose | None) -> RecordKey:
        """Add ``image`` as ``label/name``, link its file; return its new record key."""
        key = (self.counter[0], f"{label}_{image.key[1]}")
        self.counter[0] += 1
        camera = image.camera
        self.sensors[key[1]] = kapture.Camera(
            camera.model, [camera.width, camera.height, *camera.params], name=image.key[1]
        )
        name = f"{label}/{image.name}"
        self.records[key] = name
        _link(image.path, inside(self.root / IMAGES_DIR, name))
        if pose is not None:
            self.poses[key] = pose
        return key

    def write(self, with_poses: bool) -> None:
        trajectories = trajectories_to_kapture(self.poses) if with_poses else None
        kcsv.kapture_to_dir(str(self.root), kapture.Kapture(
            sensors=self.sensors, records_camera=self.records, trajectories=trajectories
        ))


def _link(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        # Absolute, so the link survives the staging directory being renamed into place.
        os.symlink(source.resolve(), target)
    except OSError:  # e.g. a file system without symlinks
        shutil.copy2(source, target)


def combine_scenes(
    scenes: list[SceneParts], out: Path, spacing_m: float = 1000.0
) -> CombinedDataset:
    """Combine ``scenes`` into one dataset at ``out`` (see the module docstring for the layout).

    Scene ``i`` is translated by ``(i * spacing_m, 0, 0)``. Every input is read before anything
    is written; ``out`` appears complete or not at all.
    """
    out = Path(out)
    # Plain tuples are welcome: rebuild them as the named parts.
    scenes = [SceneParts(label, Path(mapping), [QueryParts(q, Path(d), Path(g)) for q, d, g in qs])
              for label, mapping, qs in scenes]
    _check_labels(scenes, spacing_m)
    inputs = [_read_scene(scene) for scene in scenes]
    offsets = {s.label: (i * float(spacing_m), 0.0, 0.0) for i, s in enumerate(scenes)}
    counter = [0]
    # Every input, so that writing ``out`` cannot delete one (out holding a scene, say).
    sources = [path for scene in scenes for path in (scene.mapping_dir, *(
        part for query in scene.queries for part in (query.query_dir, query.ground_truth)))]
    with atomic_directory(out, sources, kind=OutputKind.COMBINED_DATASET) as staging:
        mapping = _SessionBuilder(staging / MAPPING, counter)
        for scene, (session, _) in zip(scenes, inputs, strict=True):
            shift = np.asarray(offsets[scene.label])
            for image in session.images:
                mapping.add(scene.label, image, offset_pose(session.poses[image.name], shift))
        mapping.write(with_poses=True)
        for scene, (_, queries) in zip(scenes, inputs, strict=True):
            for query, (session, truth) in zip(scene.queries, queries, strict=True):
                _write_query(staging, scene.label, query.label, session, truth,
                             np.asarray(offsets[scene.label]), counter)
        dataset = _layout(out, scenes, offsets)
        write_json(staging / LAYOUT_FILE, _describe(dataset, scenes, spacing_m))
    return dataset


def _check_labels(scenes: list[SceneParts], spacing_m: float) -> None:
    if not scenes:
        raise InputError("combine_scenes needs at least one scene")
    if not spacing_m > 0:
        raise InputError(f"spacing_m must be positive, got {spacing_m}")
    labels = [s.label for s in scenes]
    reserved = {MAPPING, GROUND_TRUTH, LAYOUT_FILE}
    for label in labels + [q.label for s in scenes for q in s.queries]:
        if not label or "/" in label or label.startswith(".") or label in reserved:
            raise InputError(f"label {label!r} cannot name a folder here; use another one")
    if len(set(labels)) != len(labels):
        raise InputError(f"scene labels must be unique, got {labels}")
    for scene in scenes:
        query_labels = [q.label for q in scene.queries]
        if len(set(query_labels)) != len(query_labels):
            raise InputError(f"scene {scene.label}: query labels must be unique: {query_labels}")


def _read_scene(scene: SceneParts) -> tuple[Session, list[tuple[Session, dict[RecordKey, Pose]]]]:
    for path in [scene.mapping_dir] + [q.query_dir for q in scene.queries]:
        if not path.is_dir():
            raise InputError(f"scene {scene.label}: session {path} does not exist")
    mapping = read_session(scene.mapping_dir, require_poses=True)
    queries = []
    for query in scene.queries:
        session = read_session(query.query_dir, require_poses=False)
        truth = read_trajectories(query.ground_truth)
        unknown = sorted(set(truth) - {image.key for image in session.images})
        if unknown:
            raise InputError(f"{query.ground_truth} has a pose for {unknown[0]}, which "
                             f"{query.query_dir} does not record; is it that session's?")
        queries.append((session, truth))
    return mapping, queries


def _write_query(
    staging: Path, label: str, query_label: str, session: Session,
    truth: dict[RecordKey, Pose], offset: np.ndarray, counter: list[int],
) -> None:
    builder = _SessionBuilder(staging / label / query_label, counter)
    moved: dict[RecordKey, Pose] = {}
    for image in session.images:
        key = builder.add(label, image, None)
        if image.key in truth:
            moved[key] = offset_pose(truth[image.key], offset)
    builder.write(with_poses=False)
    truth_file = staging / GROUND_TRUTH / label / query_label / "trajectories.txt"
    truth_file.parent.mkdir(parents=True)
    kcsv.trajectories_to_file(str(truth_file), trajectories_to_kapture(moved))


def _layout(
    out: Path, scenes: list[SceneParts], offsets: dict[str, tuple[float, float, float]]
) -> CombinedDataset:
    queries = {
        (s.label, q.label): CombinedQuery(
            out / s.label / q.label, out / GROUND_TRUTH / s.label / q.label / "trajectories.txt"
        )
        for s in scenes for q in s.queries
    }
    return CombinedDataset(out, out / MAPPING, queries, offsets)


def _describe(dataset: CombinedDataset, scenes: list[SceneParts], spacing_m: float) -> dict:
    """combined.json: paths relative to the dataset root, sources absolute."""
    def relative(path: Path) -> str:
        return str(path.relative_to(dataset.root))

    return {
        "spacing_m": float(spacing_m),
        "mapping": relative(dataset.mapping_dir),
        "scenes": [
            {
                "label": s.label,
                "offset_m": list(dataset.offsets[s.label]),
                "source_mapping": str(s.mapping_dir.resolve()),
                "queries": [
                    {
                        "label": q.label,
                        "query": relative(dataset.queries[s.label, q.label].query_dir),
                        "ground_truth": relative(dataset.queries[s.label, q.label].ground_truth),
                        "source_query": str(q.query_dir.resolve()),
                        "source_ground_truth": str(q.ground_truth.resolve()),
                    }
                    for q in s.queries
                ],
            }
            for s in scenes
        ],
    }
