"""Aachen Day-Night v1.0 and v1.1, as downloaded from visuallocalization.net.

```
SRC/images_upright/db/*.jpg, query/{day,night}/..., (v1.1) sequences/...
SRC/3D-models/aachen_cvpr2018_db.nvm + database_intrinsics.txt    v1.0 database poses
SRC/3D-models/aachen_v_1_1/{cameras,images,points3D}.bin          v1.1 database (COLMAP)
SRC/queries/{day,night}_time_queries_with_intrinsics.txt          NAME MODEL W H PARAMS...
```
The query poses are hidden: results go to the benchmark site, one line per query named by
its file name without folders.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlocs_core.errors import InputError
from rlocs_core.importers.colmap_model import read_colmap_model
from rlocs_core.importers.layout import (
    ImportedImage,
    LocalizationDataset,
    image_size,
    ltvl_submission,
)
from rlocs_core.importers.sources import read_intrinsics_list, read_nvm_cameras, require_file

NVM_V1_0 = Path("3D-models") / "aachen_cvpr2018_db.nvm"
INTRINSICS_V1_0 = Path("3D-models") / "database_intrinsics.txt"
MODEL_V1_1 = Path("3D-models") / "aachen_v_1_1"
QUERY_LISTS = {"day": Path("queries") / "day_time_queries_with_intrinsics.txt",
               "night": Path("queries") / "night_time_queries_with_intrinsics.txt"}
IMAGE_DIRS = ("images_upright", "images/images_upright")


def detect_version(src: Path, version: str | None) -> str:
    """``1.0`` or ``1.1``: the one asked for, else the one whose database model is there."""
    if version is not None:
        return version
    if (src / MODEL_V1_1).is_dir():
        return "1.1"
    if (src / NVM_V1_0).is_file():
        return "1.0"
    raise InputError(f"{src} holds neither {MODEL_V1_1}/ (Aachen v1.1, from aachen_v1_1.zip) "
                     f"nor {NVM_V1_0} (v1.0); give the dataset's root directory")


def image_root(src: Path, images: str | None) -> Path:
    """Where the images are: ``--images`` or the first of the usual extraction places."""
    candidates = [images] if images else list(IMAGE_DIRS)
    for candidate in candidates:
        if (src / candidate).is_dir():
            return src / candidate
    raise InputError(f"no image directory {' or '.join(str(src / c) for c in candidates)}: "
                     "unzip images/database_and_query_images.zip there, or give --images")


def database_v1_0(src: Path, images: Path) -> tuple[list[ImportedImage], str]:
    """Database poses from the NVM model, intrinsics from database_intrinsics.txt if there."""
    cameras = read_nvm_cameras(require_file(
        src, NVM_V1_0, "Aachen v1.0's database model, from 3D-models/ on the download site"))
    listed = (read_intrinsics_list(src / INTRINSICS_V1_0)
              if (src / INTRINSICS_V1_0).is_file() else None)
    database = []
    for camera in cameras:
        path = images / camera.name
        if listed is not None:
            if camera.name not in listed:
                raise InputError(f"{src / INTRINSICS_V1_0} has no intrinsics for {camera.name}, "
                                 f"which {src / NVM_V1_0} holds")
            intrinsics = listed[camera.name]
        else:
            intrinsics = camera.simple_radial(*image_size(path))
        database.append(ImportedImage(camera.name, path, intrinsics, camera.pose))
    return database, "database_intrinsics.txt" if listed is not None else "nvm"


def database_v1_1(src: Path, images: Path) -> list[ImportedImage]:
    model = read_colmap_model(src / MODEL_V1_1)
    return [ImportedImage(name, images / name, camera, pose)
            for name, (camera, pose) in model.items()]


def queries(src: Path, images: Path) -> list[ImportedImage]:
    query = []
    for condition, relative in QUERY_LISTS.items():
        listed = read_intrinsics_list(require_file(
            src, relative, f"the {condition}-time query list, from queries/ on the download "
            "site (v1.1's night list comes in aachen_v1_1.zip)"))
        query += [ImportedImage(name, images / name, camera) for name, camera in listed.items()]
    return query


def import_aachen(src: Path, options: Any) -> LocalizationDataset:
    """The ``aachen`` importer (see the module docstring)."""
    version = detect_version(Path(src), options.version)
    images = image_root(Path(src), options.images)
    if version == "1.0":
        database, intrinsics = database_v1_0(Path(src), images)
    else:
        database, intrinsics = database_v1_1(Path(src), images), "aachen_v_1_1 model"
    metadata = {
        "version": version,
        "source": str(Path(src).resolve()),
        "database_intrinsics": intrinsics,
        "query_conditions": {"day": "query/day/", "night": "query/night/"},
        "submission": ltvl_submission(f"Aachen Day-Night v{version}", "basename"),
    }
    return LocalizationDataset(f"aachen-v{version}", database, queries(Path(src), images),
                               hidden_query_poses=True, metadata=metadata)
