"""A COLMAP model (cameras, images, points3D as .bin or .txt) plus its images, to kapture.

``rlocs import colmap SRC OUT`` reads ``SRC/sparse/0``, ``SRC/sparse`` or ``SRC`` (the first
holding a model, or ``--model``), images from ``SRC/images`` (or ``--images``). Every image
of the model goes to ``mapping/`` unless ``--queries LIST`` names it (without a list there is
no ``query/``): listed images go to
``query/`` with their model poses as ground truth. A list line ``NAME MODEL W H PARAMS...``
for an image that is not in the model adds a query without a pose; then every query must be
so, and the dataset has no ground truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose
from rlocs_core.importers.layout import ImportedImage, LocalizationDataset
from rlocs_core.importers.sources import camera_from_fields, data_lines, require_file
from rlocs_core.io.names import NameSet

MODEL_FILES = ("cameras", "images", "points3D")
MODEL_DIRS = ("sparse/0", "sparse", ".")


def find_model(src: Path, model: Path | None) -> Path:
    """The model directory: ``model`` (relative to ``src``) or the first default holding one."""
    candidates = [model] if model is not None else [Path(d) for d in MODEL_DIRS]
    for candidate in candidates:
        directory = Path(src) / candidate
        if any((directory / f"{name}{ext}").is_file() for name in MODEL_FILES
               for ext in (".bin", ".txt")):
            return directory
    tried = ", ".join(str(Path(src) / c) for c in candidates)
    raise InputError(f"no COLMAP model (cameras, images, points3D as .bin or .txt) in {tried}; "
                     "give its directory with --model")


def read_colmap_model(directory: Path) -> dict[str, tuple[Camera, Pose]]:
    """{image name: (camera, cam_from_world)} of every posed image of a COLMAP model."""
    ext = ".bin" if (directory / "images.bin").is_file() else ".txt"
    for name in MODEL_FILES:
        require_file(directory, f"{name}{ext}", f"a COLMAP model has cameras{ext}, images{ext} "
                     f"and points3D{ext}")
    try:
        reconstruction = pycolmap.Reconstruction(str(directory))
    except Exception as error:  # pycolmap raises RuntimeError or ValueError with C++ text
        raise InputError(f"the COLMAP model in {directory} cannot be read ({error})") from None
    cameras = {camera_id: _camera(directory, camera)
               for camera_id, camera in reconstruction.cameras.items()}
    _check_names(directory / f"images{ext}", reconstruction.images.values())
    return {
        image.name: (cameras[image.camera_id], Pose.from_pycolmap(image.cam_from_world()))
        for image in sorted(reconstruction.images.values(), key=lambda i: i.name)
        if image.has_pose
    }


def _check_names(images_file: Path, images: Iterable[Any]) -> None:
    """Every image name of the model is valid and appears once; errors name the line of
    images.txt (of images.bin, the image id)."""
    lines: dict[str, int] = {}
    if images_file.suffix == ".txt":
        for number, fields in data_lines(images_file):
            # Image lines: IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME.
            if len(fields) >= 10:
                lines.setdefault(fields[9], number)
    names = NameSet()
    for image in images:
        names.add(image.name, f"{images_file}:{lines[image.name]}" if image.name in lines
                  else f"{images_file}: image {image.image_id}")


def _camera(directory: Path, camera: Any) -> Camera:
    try:
        return Camera(camera.model.name, int(camera.width), int(camera.height),
                      tuple(float(v) for v in np.asarray(camera.params)))
    except InputError as error:
        raise InputError(f"{directory}: camera {camera.camera_id}: {error}") from None


def read_query_list(path: Path) -> dict[str, Camera | None]:
    """``NAME`` or ``NAME MODEL W H PARAMS...`` per line: {name: intrinsics or None}."""
    queries: dict[str, Camera | None] = {}
    names = NameSet()
    for number, fields in data_lines(path):
        names.add(fields[0], f"{path}:{number}")
        queries[fields[0]] = camera_from_fields(path, number, fields[1:]) if len(fields) > 1 \
            else None
    if not queries:
        raise InputError(f"{path} lists no query images")
    return queries


def split_model(
    model: dict[str, tuple[Camera, Pose]], images: Path, queries: dict[str, Camera | None],
    where: Path,
) -> tuple[list[ImportedImage], list[ImportedImage], bool]:
    """(mapping, query, hidden): model images not in ``queries`` map; listed ones query."""
    mapping = [ImportedImage(name, images / name, camera, pose)
               for name, (camera, pose) in model.items() if name not in queries]
    query = []
    for name, camera in queries.items():
        if name in model:
            query.append(ImportedImage(name, images / name, model[name][0], model[name][1]))
        elif camera is not None:
            query.append(ImportedImage(name, images / name, camera))
        else:
            raise InputError(f"{where}: query {name} is not in the COLMAP model; give its "
                             "intrinsics on its line (NAME MODEL WIDTH HEIGHT PARAMS...)")
    posed = [image.pose is not None for image in query]
    if any(posed) and not all(posed):
        raise InputError(f"{where}: some queries are in the model (with poses) and some are "
                         "not; list either only model images or only images with intrinsics")
    return mapping, query, bool(query) and not any(posed)


def import_colmap(src: Path, options: Any) -> LocalizationDataset:
    """The ``colmap`` importer (see the module docstring)."""
    model_dir = find_model(src, options.model)
    model = read_colmap_model(model_dir)
    if not model:
        raise InputError(f"the COLMAP model in {model_dir} has no registered images")
    images = Path(src) / (options.images or "images")
    queries = read_query_list(Path(options.queries)) if options.queries else {}
    mapping, query, hidden = split_model(model, images, queries, Path(options.queries or "."))
    metadata: dict[str, Any] = {"source": str(Path(src).resolve()),
                                "model": str(model_dir.resolve())}
    return LocalizationDataset("colmap", mapping, query, hidden, metadata)
