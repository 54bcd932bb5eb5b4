"""Microsoft 7-Scenes, one scene (e.g. ``chess/``) with its sequences extracted.

```
SRC/TrainSplit.txt, TestSplit.txt     one line per sequence: sequence1, sequence3, ...
SRC/seq-01/frame-000000.color.png     640x480 RGB
SRC/seq-01/frame-000000.pose.txt      camera-to-world, 4x4, metres
```
Train sequences map, test sequences query, with their poses as ground truth. The dataset
publishes one set of intrinsics, focal 585 px and principal point (320, 240) (the depth
camera's, which the poses were tracked with); ``--focal`` sets another focal, e.g. 525 as
hloc and kapture use for the colour images. A frame whose pose holds no finite rigid
transform (a few tracking failures) is skipped and listed in the metadata.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.geometry import Camera, Pose
from rlocs_core.importers.layout import ImportedImage, LocalizationDataset
from rlocs_core.importers.sources import data_lines, require_dir, require_file

SPLITS = {"mapping": "TrainSplit.txt", "query": "TestSplit.txt"}
WIDTH, HEIGHT = 640, 480
FOCAL, CX, CY = 585.0, 320.0, 240.0
SEQUENCE = re.compile(r"sequence(\d+)$", re.IGNORECASE)
ROTATION_TOLERANCE = 1e-2


def read_split(path: Path) -> list[str]:
    """Sequence folder names (``seq-01``) of a split file."""
    sequences = []
    for number, fields in data_lines(path):
        match = SEQUENCE.match(fields[0])
        if match is None:
            raise InputError(f"{path}:{number}: expected 'sequenceN', got {fields[0]!r}")
        sequences.append(f"seq-{int(match.group(1)):02d}")
    if not sequences:
        raise InputError(f"{path} lists no sequences")
    return sequences


def read_pose(path: Path) -> Pose | None:
    """cam_from_world from a camera-to-world 4x4 file; None if it is not a finite rigid
    transform. The rotation is projected onto the nearest rotation matrix (the files keep
    about six digits)."""
    try:
        matrix = np.loadtxt(path, dtype=np.float64)
    except (OSError, ValueError) as error:
        raise InputError(f"{path} cannot be read as a 4x4 matrix ({error})") from None
    if matrix.shape != (4, 4):
        raise InputError(f"{path} holds a {matrix.shape} array; expected a 4x4 matrix")
    if not np.all(np.isfinite(matrix)):
        return None
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    rotation = u @ vt
    if np.linalg.det(rotation) < 0 or np.abs(rotation - matrix[:3, :3]).max() > \
            ROTATION_TOLERANCE:
        return None
    return Pose(rotation, matrix[:3, 3]).inverse()


def sequence_images(src: Path, sequence: str, camera: Camera,
                    skipped: list[str]) -> list[ImportedImage]:
    folder = require_dir(src, sequence, "a sequence the split file names; extract "
                         f"{sequence}.zip into the scene directory")
    images = []
    for path in sorted(folder.glob("frame-*.color.png")):
        frame = path.name.removesuffix(".color.png")
        pose = read_pose(require_file(folder, f"{frame}.pose.txt", f"the pose of {path.name}"))
        name = f"{sequence}/{path.name}"
        if pose is None:
            skipped.append(name)
        else:
            images.append(ImportedImage(name, path, camera, pose))
    if not images:
        raise InputError(f"{folder} holds no frame-*.color.png with a valid pose")
    return images


def import_7scenes(src: Path, options: Any) -> LocalizationDataset:
    """The ``7scenes`` importer (see the module docstring)."""
    src = Path(src)
    focal = FOCAL if options.focal is None else float(options.focal)
    if not focal > 0:
        raise InputError(f"--focal must be positive, got {options.focal}")
    camera = Camera("SIMPLE_PINHOLE", WIDTH, HEIGHT, (focal, CX, CY))
    skipped: list[str] = []
    sessions = {}
    for session, split in SPLITS.items():
        sequences = read_split(require_file(src, split, "a 7-Scenes scene has TrainSplit.txt "
                                            "and TestSplit.txt"))
        sessions[session] = [image for sequence in sequences
                             for image in sequence_images(src, sequence, camera, skipped)]
    metadata = {"scene": src.resolve().name, "source": str(src.resolve()), "focal": focal,
                "skipped_invalid_pose": skipped}
    return LocalizationDataset("7scenes", sessions["mapping"], sessions["query"],
                               metadata=metadata)
