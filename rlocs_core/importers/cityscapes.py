"""Cityscapes (fine annotations) for segmentation, in the Cityscapes layout with train ids.

Reads the official layout, ``SRC/leftImg8bit/<split>/<city>/<stem>_leftImg8bit.png`` and
``SRC/gtFine/<split>/<city>/<stem>_gtFine_labelIds.png`` (``_labelTrainIds.png`` if
cityscapesScripts made them), or a flat folder of such files (as ``../shared``'s sample),
taken as one split. Writes

```
OUT/leftImg8bit/<split>/<city>/<stem>_leftImg8bit.png            linked or copied
OUT/gtFine/<split>/<city>/<stem>_gtFine_labelTrainIds.png        linked, or made from labelIds
OUT/rlocs_dataset.json                                           splits, counts, label space
```
Train ids follow cityscapesScripts' ``labels.py``: 19 classes, 255 for ignored ids. The
output is what ``rlocs_core.segmentation.datasets.cityscapes_samples`` (training, mIoU) reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import OutputKind, atomic_directory, write_json
from rlocs_core.importers.layout import METADATA, image_size, transfer_files
from rlocs_core.io.names import inside
from rlocs_core.segmentation.labels import IGNORE_ID as IGNORE

IMAGE_SUFFIX = "_leftImg8bit.png"
IDS_SUFFIX = "_gtFine_labelIds.png"
TRAIN_IDS_SUFFIX = "_gtFine_labelTrainIds.png"
# cityscapesScripts labels.py: label id -> train id, for the ids that have one.
TRAIN_ID_OF_ID = {7: 0, 8: 1, 11: 2, 12: 3, 13: 4, 17: 5, 19: 6, 20: 7, 21: 8, 22: 9, 23: 10,
                  24: 11, 25: 12, 26: 13, 27: 14, 28: 15, 31: 16, 32: 17, 33: 18}
SPLITS_WITH_LABELS = ("train", "val")  # the test split's gtFine files hold no labels


def train_id_table() -> np.ndarray:
    """(256,) uint8: the train id of every label id (255 where it has none)."""
    table = np.full(256, IGNORE, np.uint8)
    for label_id, train_id in TRAIN_ID_OF_ID.items():
        table[label_id] = train_id
    return table


def read_label_image(path: Path) -> np.ndarray:
    """A single-channel 8-bit label image."""
    try:
        with Image.open(path) as image:
            labels = np.asarray(image)
    except (OSError, ValueError) as error:
        raise InputError(f"{path} cannot be read as a label image ({error})") from None
    if labels.ndim != 2 or labels.dtype != np.uint8:
        raise InputError(f"{path} is not a single-channel 8-bit label image "
                         f"(shape {labels.shape}, {labels.dtype}); use gtFine's label files")
    return labels


def train_ids_from_ids(path: Path) -> np.ndarray:
    """The train-id image of a ``_labelIds.png`` file."""
    return train_id_table()[read_label_image(path)]


def check_train_ids(path: Path) -> None:
    """A ``_labelTrainIds.png`` must hold train ids only (0-18 and 255)."""
    valid = np.append(np.arange(len(TRAIN_ID_OF_ID)), IGNORE)
    unknown = np.setdiff1d(np.unique(read_label_image(path)), valid)
    if len(unknown):
        raise InputError(f"{path} holds values {unknown.tolist()} that are no Cityscapes train "
                         "ids; remake it with cityscapesScripts' createTrainIdLabelImgs, or "
                         "remove it so that rlocs makes it from the labelIds")


def find_frames(src: Path, splits: list[str] | None, flat_split: str) -> list[tuple[str, Path]]:
    """(split, image path) of every frame, official layout or flat folder."""
    if (src / "leftImg8bit").is_dir():
        names = splits or [s for s in SPLITS_WITH_LABELS if (src / "leftImg8bit" / s).is_dir()]
        frames = []
        for split in names:
            root = src / "leftImg8bit" / split
            if not root.is_dir():
                raise InputError(f"{root} is missing: extract leftImg8bit_trainvaltest.zip "
                                 f"there, or choose another --split")
            frames += [(split, p) for p in sorted(root.glob(f"*/*{IMAGE_SUFFIX}"))]
    else:
        frames = [(flat_split, p) for p in sorted(src.glob(f"*{IMAGE_SUFFIX}"))]
    if not frames:
        raise InputError(f"{src} holds no *{IMAGE_SUFFIX} images (neither under leftImg8bit/"
                         "<split>/<city>/ nor directly); give the Cityscapes root directory")
    return frames


def label_source(src: Path, split: str, image: Path) -> tuple[Path, bool]:
    """The frame's label file and whether it already holds train ids."""
    stem = image.name.removesuffix(IMAGE_SUFFIX)
    folder = (src / "gtFine" / split / image.parent.name if (src / "leftImg8bit").is_dir()
              else image.parent)
    if (folder / f"{stem}{TRAIN_IDS_SUFFIX}").is_file():
        return folder / f"{stem}{TRAIN_IDS_SUFFIX}", True
    if (folder / f"{stem}{IDS_SUFFIX}").is_file():
        return folder / f"{stem}{IDS_SUFFIX}", False
    raise InputError(f"{folder / (stem + IDS_SUFFIX)} is missing: the fine annotations of "
                     f"{image.name} (extract gtFine_trainvaltest.zip)")


def import_cityscapes(src: Path, out: Path, options: Any, copy: bool, show_progress: bool) -> Path:
    """The ``cityscapes`` importer (see the module docstring)."""
    src = Path(src)
    frames = find_frames(src, options.split, options.split[0] if options.split else "val")
    with atomic_directory(Path(out), [src], kind=OutputKind.DATASET) as staging:
        transfers, counts = [], {}
        for split, image in tqdm(frames, desc="labels", unit="image", leave=False,
                                 disable=not show_progress):
            city = image.name.split("_")[0]
            stem = image.name.removesuffix(IMAGE_SUFFIX)
            label, has_train_ids = label_source(src, split, image)
            if image_size(image) != image_size(label):
                raise InputError(f"{label} is {image_size(label)} but {image} is "
                                 f"{image_size(image)}; labels must match their image")
            # --split names a folder: it may not lead out of OUT either.
            target = inside(staging, Path("gtFine", split, city, f"{stem}{TRAIN_IDS_SUFFIX}"))
            if has_train_ids:
                check_train_ids(label)
                transfers.append((label, target))
            else:
                target.parent.mkdir(parents=True, exist_ok=True)
                Image.fromarray(train_ids_from_ids(label)).save(target)
            transfers.append((image, inside(staging, Path("leftImg8bit", split, city,
                                                          image.name))))
            counts[split] = counts.get(split, 0) + 1
        transfer_files(transfers, copy, show_progress, "images")
        write_json(staging / METADATA, {
            "layout_version": 1, "kind": "segmentation", "dataset": "cityscapes",
            "rlocs_version": __version__, "source": str(src.resolve()),
            "images": "copied" if copy else "linked", "splits": counts,
            "labels": "gtFine/<split>/<city>/<stem>_gtFine_labelTrainIds.png",
            "label_space": "cityscapes train ids (19 classes, 255 ignore)",
        })
    return Path(out)
