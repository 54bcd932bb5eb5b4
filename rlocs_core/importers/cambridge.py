"""Cambridge Landmarks (PoseNet), one scene as downloaded from its project page.

```
SRC/dataset_train.txt, dataset_test.txt   3 header lines, then
                                          IMAGE X Y Z W P Q R
SRC/reconstruction.nvm                    VisualSfM model: focal and distortion per image
SRC/seq*/frame*.png                       the images
```
X Y Z is the camera centre and W P Q R the world-to-camera rotation (the NVM's own values),
so ``cam_from_world = (R, -R C)``. The NVM names the frames ``.jpg`` where the images and
split files say ``.png``: they are matched without the extension. The NVM's focal length is
for the frames as distributed; the principal point is the image centre. Frames the NVM lacks
(two of ShopFacade's) cannot be calibrated and are skipped, and listed in the metadata.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.geometry import Pose
from rlocs_core.importers.layout import ImportedImage, LocalizationDataset, image_size
from rlocs_core.importers.sources import (
    NvmCamera,
    data_lines,
    floats,
    read_nvm_cameras,
    require_file,
)
from rlocs_core.io.names import NameSet

SPLITS = {"mapping": "dataset_train.txt", "query": "dataset_test.txt"}
HEADER_LINES = 3


def read_split(path: Path) -> dict[str, Pose]:
    """{image: cam_from_world} of a ``dataset_*.txt`` file."""
    poses: dict[str, Pose] = {}
    names = NameSet()
    for number, fields in data_lines(path, skip=HEADER_LINES):
        if len(fields) != 8:
            raise InputError(f"{path}:{number}: expected 'IMAGE X Y Z W P Q R', got "
                             f"{' '.join(fields)!r}")
        names.add(fields[0], f"{path}:{number}")
        values = floats(path, number, fields[1:], "the position and quaternion")
        if np.linalg.norm(values[3:]) < 1e-12:
            raise InputError(f"{path}:{number}: the quaternion is zero")
        rotation = Pose.from_quaternion(np.asarray(values[3:]), np.zeros(3)).rotation
        poses[fields[0]] = Pose(rotation, -rotation @ np.asarray(values[:3]))
    if not poses:
        raise InputError(f"{path} lists no images after its {HEADER_LINES} header lines")
    return poses


def _stem(name: str) -> str:
    return str(Path(name).with_suffix(""))


def split_images(src: Path, split: str, cameras: dict[str, NvmCamera],
                 skipped: list[str]) -> list[ImportedImage]:
    poses = read_split(require_file(src, SPLITS[split], "a Cambridge Landmarks scene has "
                                    "dataset_train.txt and dataset_test.txt"))
    images = []
    for name, pose in poses.items():
        camera = cameras.get(_stem(name))
        if camera is None:
            skipped.append(name)
            continue
        path = src / name
        images.append(ImportedImage(name, path, camera.simple_radial(*image_size(path)), pose))
    return images


def import_cambridge(src: Path, options: Any) -> LocalizationDataset:
    """The ``cambridge`` importer (see the module docstring)."""
    src = Path(src)
    nvm = require_file(src, "reconstruction.nvm", "the scene's VisualSfM model, which holds "
                       "the focal lengths")
    cameras = {_stem(c.name): c for c in read_nvm_cameras(nvm)}
    skipped: list[str] = []
    mapping = split_images(src, "mapping", cameras, skipped)
    query = split_images(src, "query", cameras, skipped)
    metadata = {"scene": src.resolve().name, "source": str(src.resolve()),
                "skipped_not_in_nvm": skipped}
    return LocalizationDataset("cambridge", mapping, query, metadata=metadata)
