"""The rlocs dataset layout every localization importer writes, and the writer.

```
OUT/mapping/sensors/{sensors.txt, records_camera.txt, trajectories.txt, records_data/...}
OUT/query/sensors/{sensors.txt, records_camera.txt, records_data/...}   (absent: no queries)
OUT/ground_truth/trajectories.txt      the query poses, keyed like query/records_camera.txt
                                       (absent when the benchmark keeps them hidden)
OUT/rlocs_dataset.json                 what was imported, from where, and for hidden poses
                                       the benchmark site and its submission format
```
Images are linked (absolute symbolic links) or copied into ``records_data``.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import kapture
import kapture.io.csv as kcsv
from PIL import Image
from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import (
    OutputKind,
    atomic_directory,
    check_output_directory,
    write_json,
)
from rlocs_core.geometry import Camera, Pose
from rlocs_core.io.names import NameSet, inside
from rlocs_core.io.sessions import IMAGES_DIR, RecordKey, trajectories_to_kapture

METADATA = "rlocs_dataset.json"
GROUND_TRUTH = Path("ground_truth") / "trajectories.txt"
LAYOUT_VERSION = 1
LTVL_SITE = "https://www.visuallocalization.net"


@dataclass(frozen=True, eq=False)
class ImportedImage:
    """One image to import: its record name, the file it comes from, intrinsics, pose."""

    name: str
    source: Path
    camera: Camera
    pose: Pose | None = None  # cam_from_world; None where unknown or hidden


@dataclass(eq=False)
class LocalizationDataset:
    """A mapping session with poses and a query session, ready to be written."""

    dataset: str
    mapping: list[ImportedImage]
    query: list[ImportedImage]
    hidden_query_poses: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)


def ltvl_submission(benchmark: str, name_rule: str) -> dict[str, Any]:
    """Metadata of a benchmark whose query poses are hidden: where and what to submit."""
    return {
        "benchmark": benchmark,
        "site": LTVL_SITE,
        "format": "ltvl",
        "line": "NAME qw qx qy qz tx ty tz (world-to-camera, as results_ltvl.txt)",
        "name": name_rule,
    }


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header; an ``InputError`` naming the file otherwise."""
    if not path.is_file():
        raise InputError(f"image {path} does not exist; the dataset is incomplete (re-extract "
                         "its archives) or the source directory is not the dataset's root")
    try:
        with Image.open(path) as image:
            return image.size
    except (OSError, ValueError) as error:
        raise InputError(f"image {path} cannot be read as an image ({error}); replace it") from None


def check_sizes(images: Sequence[ImportedImage], show_progress: bool, what: str) -> None:
    """Every image must exist and have its camera's size (intrinsics are in those pixels)."""
    for image in tqdm(images, desc=f"checking {what} images", unit="image", leave=False,
                      disable=not show_progress):
        width, height = image_size(image.source)
        if (width, height) != (image.camera.width, image.camera.height):
            raise InputError(
                f"image {image.source} is {width}x{height} pixels but its intrinsics are for "
                f"{image.camera.width}x{image.camera.height}; use the images the dataset's "
                "calibration was made for (e.g. not a resized copy)")


def write_localization_dataset(
    dataset: LocalizationDataset, out: Path, sources: Iterable[Path], copy: bool = False,
    show_progress: bool = True,
) -> Path:
    """Write ``dataset`` to ``out`` atomically; ``sources`` are the inputs it must not hold."""
    _check_dataset(dataset)
    inputs = list(sources)
    # Before the checks, not after.
    check_output_directory(Path(out), inputs, kind=OutputKind.DATASET)
    check_sizes(dataset.mapping, show_progress, "mapping")
    check_sizes(dataset.query, show_progress, "query")
    with atomic_directory(Path(out), inputs, kind=OutputKind.DATASET) as staging:
        write_session(staging / "mapping", dataset.mapping, True, copy, show_progress)
        query_keys = (write_session(staging / "query", dataset.query, False, copy,
                                    show_progress) if dataset.query else {})
        has_truth = bool(dataset.query) and not dataset.hidden_query_poses
        if has_truth:
            (staging / GROUND_TRUTH).parent.mkdir()
            truth = {query_keys[i.name]: i.pose for i in dataset.query if i.pose is not None}
            kcsv.trajectories_to_file(str(staging / GROUND_TRUTH), trajectories_to_kapture(truth))
        write_json(staging / METADATA, {
            "layout_version": LAYOUT_VERSION,
            "kind": "localization",
            "dataset": dataset.dataset,
            "rlocs_version": __version__,
            "images": "copied" if copy else "linked",
            "num_mapping": len(dataset.mapping),
            "num_query": len(dataset.query),
            "ground_truth": str(GROUND_TRUTH) if has_truth else None,
            "hidden_query_poses": dataset.hidden_query_poses,
            **dataset.metadata,
        })
    return Path(out)


def _check_dataset(dataset: LocalizationDataset) -> None:
    if not dataset.mapping:
        raise InputError(f"{dataset.dataset}: the mapping set is empty; check the source "
                         "directory and the split or list files")
    for what, images in (("mapping", dataset.mapping), ("query", dataset.query)):
        # The importers check the names where they read them; this holds for any dataset.
        names = NameSet()
        for number, image in enumerate(images):
            names.add(image.name, f"{dataset.dataset}: {what} image {number}")
    missing = [i.name for i in dataset.mapping if i.pose is None]
    if missing:
        raise InputError(f"{dataset.dataset}: mapping image {missing[0]} has no pose "
                         f"({len(missing)} in all); a mapping session needs every pose")
    if not dataset.hidden_query_poses:
        missing = [i.name for i in dataset.query if i.pose is None]
        if missing:
            raise InputError(f"{dataset.dataset}: query image {missing[0]} has no "
                             f"ground-truth pose ({len(missing)} in all)")


def write_session(root: Path, images: Sequence[ImportedImage], with_poses: bool, copy: bool,
                  show_progress: bool) -> dict[str, RecordKey]:
    """A kapture session of ``images`` (record order = list order); returns their keys."""
    sensors = kapture.Sensors()
    records = kapture.RecordsCamera()
    sensor_of: dict[Camera, str] = {}
    keys: dict[str, RecordKey] = {}
    for timestamp, image in enumerate(images):
        if image.camera not in sensor_of:
            sensor_id = f"cam_{len(sensor_of):05d}"
            sensor_of[image.camera] = sensor_id
            sensors[sensor_id] = kapture.Camera(
                image.camera.model,
                [image.camera.width, image.camera.height, *image.camera.params],
                name=sensor_id)
        keys[image.name] = (timestamp, sensor_of[image.camera])
        records[keys[image.name]] = image.name
    (root / "sensors").mkdir(parents=True)
    kcsv.sensors_to_file(str(root / "sensors" / "sensors.txt"), sensors)
    kcsv.records_camera_to_file(str(root / "sensors" / "records_camera.txt"), records)
    if with_poses:
        poses = {keys[i.name]: i.pose for i in images if i.pose is not None}
        kcsv.trajectories_to_file(str(root / "sensors" / "trajectories.txt"),
                                  trajectories_to_kapture(poses))
    transfer_files([(i.source, inside(root / IMAGES_DIR, i.name)) for i in images], copy,
                   show_progress, f"{'copying' if copy else 'linking'} {root.name} images")
    return keys


def transfer_files(pairs: Sequence[tuple[Path, Path]], copy: bool, show_progress: bool,
                   description: str) -> None:
    """Copy each (source, target), or link it by an absolute symbolic link."""
    for source, target in tqdm(pairs, desc=description, unit="file", leave=False,
                               disable=not show_progress):
        target.parent.mkdir(parents=True, exist_ok=True)
        if copy:
            shutil.copyfile(source, target)
        else:
            target.symlink_to(Path(source).resolve())
