"""Training data for segmentation: image/label pairs found on disk, and seeded augmentation.

Three layouts are recognised in a data directory:

* **Cityscapes**: ``leftImg8bit/<split>/<city>/<stem>_leftImg8bit.png`` with
  ``gtFine/<split>/<city>/<stem>_gtFine_labelTrainIds.png`` (made by cityscapesscripts'
  ``createTrainIdLabelImgs``);
* **flat Cityscapes** (``../shared/datasets/cityscapes_sample``): both files side by side;
* **a synthetic street** of ``rlocs_core.synthetic`` (``scene.json``):
  ``<session>/sensors/records_data/<stem>.png`` with ``annotations/<session>/<stem>.labels.png``.

Labels are Cityscapes train ids (0-18, 255 ignored). Every sample of a batch is drawn and
augmented from ``(seed, position)`` alone, where ``position`` counts samples since the start
of training: a resumed run draws exactly what an uninterrupted one would.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.errors import InputError
from rlocs_core.io.images import DECODE_FLAGS

IMAGE_SUFFIX = "_leftImg8bit.png"
LABEL_SUFFIX = "_gtFine_labelTrainIds.png"
SYNTHETIC_MANIFEST = "scene.json"
IGNORE_INDEX = 255


@dataclass(frozen=True)
class Sample:
    """One training image and its train-id label image."""

    image: Path
    label: Path


class AugmentConfig(BaseModel):
    """Random scale, crop and horizontal flip (BiSeNetV2's training augmentation)."""

    model_config = ConfigDict(extra="forbid")

    crop: tuple[int, int] = Field((512, 1024), description="(height, width) of training crops")
    scale_range: tuple[float, float] = Field(
        (0.25, 2.0), description="images are resized by a factor drawn uniformly from this "
        "range before cropping (of their size on disk)")
    flip: bool = Field(True, description="mirror half of the crops left to right")


def _pairs(images: list[Path], label_of: dict[Path, Path], where: Path) -> list[Sample]:
    missing = [image for image in images if not label_of[image].is_file()]
    if missing:
        raise InputError(f"{len(missing)} image(s) in {where} have no label file, e.g. "
                         f"{label_of[missing[0]]}; Cityscapes' *_labelTrainIds.png are made by "
                         "cityscapesscripts' createTrainIdLabelImgs")
    return [Sample(image, label_of[image]) for image in images]


def cityscapes_samples(root: Path, split: str = "train") -> list[Sample]:
    """The samples of a Cityscapes directory (nested or flat layout)."""
    nested = root / "leftImg8bit" / split
    if nested.is_dir():
        images = sorted(nested.glob(f"*/*{IMAGE_SUFFIX}"))
        label_of = {image: root / "gtFine" / split / image.parent.name /
                    image.name.replace(IMAGE_SUFFIX, LABEL_SUFFIX) for image in images}
        return _pairs(images, label_of, nested)
    images = sorted(root.glob(f"*{IMAGE_SUFFIX}"))
    label_of = {image: image.with_name(image.name.replace(IMAGE_SUFFIX, LABEL_SUFFIX))
                for image in images}
    return _pairs(images, label_of, root)


def synthetic_samples(scene: Path, sessions: tuple[str, ...] | None = None) -> list[Sample]:
    """The rendered images of a synthetic street and their label images; ``sessions``:
    which (``mapping``, ``query_day``, ``query_night``), default all of them."""
    annotations = scene / "annotations"
    if not annotations.is_dir():
        raise InputError(f"synthetic scene {scene} has no annotations/ directory; generate it "
                         "with rlocs_core.synthetic.generate_scene")
    # By default every session with label images (a scene may have no queries).
    names = sessions or tuple(sorted(d.name for d in annotations.iterdir()
                                     if d.is_dir() and any(d.glob("*.labels.png"))))
    samples: list[Sample] = []
    for session in names:
        images = sorted((scene / session / "sensors" / "records_data").glob("*.png"))
        if not images:
            raise InputError(f"synthetic scene {scene} has no images in session {session!r}")
        label_of = {image: annotations / session / f"{image.stem}.labels.png"
                    for image in images}
        samples += _pairs(images, label_of, scene / session)
    return samples


def find_samples(root: Path, split: str = "train") -> list[Sample]:
    """The samples of a data directory in any of the layouts of the module docstring."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"training data directory {root} does not exist; give a Cityscapes "
                         "directory (leftImg8bit/, gtFine/) or a synthetic scene")
    samples = (synthetic_samples(root) if (root / SYNTHETIC_MANIFEST).is_file()
               else cityscapes_samples(root, split))
    if not samples:
        raise InputError(
            f"training data directory {root} holds no training images: expected "
            f"leftImg8bit/{split}/<city>/*{IMAGE_SUFFIX} with gtFine/{split}/<city>/"
            f"*{LABEL_SUFFIX}, the same two files side by side, or a synthetic scene "
            f"({SYNTHETIC_MANIFEST}, annotations/)")
    return samples


def read_sample(sample: Sample) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) RGB uint8 and (H, W) uint8 labels of one sample, checked."""
    image = cv2.imread(str(sample.image), DECODE_FLAGS)  # labels are stored pixels
    if image is None:
        raise InputError(f"image {sample.image} cannot be read; replace or remove it")
    labels = cv2.imread(str(sample.label), cv2.IMREAD_UNCHANGED)
    if labels is None or labels.ndim != 2:
        raise InputError(f"label image {sample.label} cannot be read as one channel of train "
                         "ids; replace it with the *_labelTrainIds.png of its image")
    if labels.shape != image.shape[:2]:
        raise InputError(f"label image {sample.label} is {labels.shape[1]}x{labels.shape[0]} "
                         f"but its image {sample.image} is {image.shape[1]}x{image.shape[0]}")
    return np.ascontiguousarray(image[..., ::-1]), labels.astype(np.uint8)


def augment(image: np.ndarray, labels: np.ndarray, config: AugmentConfig,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random scale, a random crop (padded with black / ignore where the image is smaller),
    random horizontal flip."""
    scale = rng.uniform(*config.scale_range)
    height, width = labels.shape
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    image = cv2.resize(image, size, interpolation=cv2.INTER_LINEAR)
    labels = cv2.resize(labels, size, interpolation=cv2.INTER_NEAREST)
    crop_h, crop_w = config.crop
    pad_h, pad_w = max(0, crop_h - size[1]), max(0, crop_w - size[0])
    if pad_h or pad_w:
        image = np.pad(image, ((0, pad_h), (0, pad_w), (0, 0)))
        labels = np.pad(labels, ((0, pad_h), (0, pad_w)), constant_values=IGNORE_INDEX)
    top = int(rng.integers(0, labels.shape[0] - crop_h + 1))
    left = int(rng.integers(0, labels.shape[1] - crop_w + 1))
    image = image[top:top + crop_h, left:left + crop_w]
    labels = labels[top:top + crop_h, left:left + crop_w]
    if config.flip and rng.random() < 0.5:
        image, labels = image[:, ::-1], labels[:, ::-1]
    return np.ascontiguousarray(image), np.ascontiguousarray(labels)


class TrainingStream(torch.utils.data.Dataset):
    """Item ``position`` is the position-th training sample: an epoch-wise seeded shuffle of
    the samples picks the image, a generator seeded by (seed, position) augments it.
    Images are (3, H, W) float in [0, 1]; labels (H, W) int64."""

    def __init__(self, samples: list[Sample], config: AugmentConfig, seed: int,
                 length: int) -> None:
        self.samples = samples
        self.config = config
        self.seed = seed
        self.length = length

    def __len__(self) -> int:
        return self.length

    def sample_index(self, position: int) -> int:
        epoch, at = divmod(position, len(self.samples))
        order = np.random.default_rng([self.seed, 0, epoch]).permutation(len(self.samples))
        return int(order[at])

    def __getitem__(self, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        image, labels = read_sample(self.samples[self.sample_index(position)])
        rng = np.random.default_rng([self.seed, 1, position])
        image, labels = augment(image, labels, self.config, rng)
        return (torch.from_numpy(image).permute(2, 0, 1).float().div_(255.0),
                torch.from_numpy(labels).long())
