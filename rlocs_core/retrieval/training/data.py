"""Training data for the retrieval network: (image, landmark) lists, images and augmentations.

Three CSV layouts are read, told apart by their header (docs/retrieval.md):

* Google Landmarks v2 ``train.csv``: ``id,url,landmark_id``;
* Google Landmarks v2 ``train_clean.csv``: ``landmark_id,images``, the images a
  space-separated list of ids;
* a plain ``path,landmark_id`` list, paths relative to the image root (or absolute).

A GLDv2 id names the file ``ROOT/a/b/c/abc....jpg`` (its first three characters are the
folders), the layout the dataset's tar files unpack to. Landmark ids are any strings; they
become class indices in sorted order.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from rlocs_core.errors import InputError
from rlocs_core.io.images import read_image, resize_to_max_size

GLDV2_TRAIN_HEADER = ["id", "url", "landmark_id"]
GLDV2_CLEAN_HEADER = ["landmark_id", "images"]
PLAIN_HEADER = ["path", "landmark_id"]
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True, eq=False)
class TrainingSet:
    """Image paths with class indices; ``landmarks[i]`` is the landmark id of class i."""

    paths: list[Path]
    labels: np.ndarray
    landmarks: list[str]


def gldv2_path(root: Path, image_id: str) -> Path:
    """Where Google Landmarks v2 keeps image ``image_id``: ROOT/a/b/c/abc....jpg."""
    return root / image_id[0] / image_id[1] / image_id[2] / f"{image_id}.jpg"


def read_training_csv(csv_path: Path, root: Path | None) -> TrainingSet:
    """The samples a training CSV lists, every image checked to exist (errors name the line)."""
    pairs = list(_read_pairs(Path(csv_path), root))
    if not pairs:
        raise InputError(f"training CSV {csv_path} lists no images; give one with at least "
                         "two landmarks")
    missing = [(line, path) for line, path, _ in pairs if not path.is_file()]
    if missing:
        line, path = missing[0]
        raise InputError(f"training CSV {csv_path} line {line}: image {path} does not exist "
                         f"({len(missing)} of {len(pairs)} images are missing); check --images")
    return _training_set([(path, landmark) for _, path, landmark in pairs], str(csv_path))


def _training_set(pairs: list[tuple[Path, str]], where: str) -> TrainingSet:
    landmarks = sorted({landmark for _, landmark in pairs})
    if len(landmarks) < 2:
        raise InputError(f"{where}: all {len(pairs)} images are of one landmark "
                         f"({landmarks[0]!r}); ArcFace needs at least two")
    index = {landmark: i for i, landmark in enumerate(landmarks)}
    return TrainingSet([path for path, _ in pairs],
                       np.array([index[landmark] for _, landmark in pairs], np.int64), landmarks)


def _read_pairs(csv_path: Path, root: Path | None) -> Iterable[tuple[int, Path, str]]:
    """(line number, image path, landmark id) for every image the CSV lists."""
    if not csv_path.is_file():
        raise InputError(f"training CSV {csv_path} does not exist")
    with csv_path.open(newline="", encoding="utf-8-sig") as stream:  # a BOM is no header
        rows = csv.reader(stream)
        header = [field.strip() for field in next(rows, [])]
        if header not in (GLDV2_TRAIN_HEADER, GLDV2_CLEAN_HEADER, PLAIN_HEADER):
            raise InputError(
                f"training CSV {csv_path} line 1: header {','.join(header)!r} is none of "
                f"{','.join(GLDV2_TRAIN_HEADER)!r} (GLDv2 train.csv), "
                f"{','.join(GLDV2_CLEAN_HEADER)!r} (GLDv2 train_clean.csv) or "
                f"{','.join(PLAIN_HEADER)!r}"
            )
        if header != PLAIN_HEADER and root is None:
            raise InputError(f"training CSV {csv_path} lists GLDv2 ids: give the image root "
                             "with --images")
        for line, row in enumerate(rows, start=2):
            if not row or not "".join(row).strip():
                continue
            yield from _parse_row(header, row, line, csv_path, root)


def _parse_row(header: list[str], row: list[str], line: int, csv_path: Path,
               root: Path | None) -> Iterable[tuple[int, Path, str]]:
    where = f"training CSV {csv_path} line {line}"
    if len(row) != len(header):
        raise InputError(f"{where}: {len(row)} fields, the header has {len(header)} "
                         f"({','.join(header)})")
    fields = dict(zip(header, (value.strip() for value in row), strict=True))
    landmark = fields["landmark_id"]
    if not landmark:
        raise InputError(f"{where}: empty landmark_id")
    if header == PLAIN_HEADER:
        if not fields["path"]:
            raise InputError(f"{where}: empty path")
        path = Path(fields["path"])
        yield line, path if path.is_absolute() or root is None else root / path, landmark
        return
    ids = fields["images"].split() if header == GLDV2_CLEAN_HEADER else [fields["id"]]
    if not ids:
        raise InputError(f"{where}: landmark {landmark} lists no images")
    for image_id in ids:
        if len(image_id) < 3 or not image_id.isalnum():
            raise InputError(f"{where}: {image_id!r} is not a GLDv2 image id (alphanumeric, "
                             "at least 3 characters)")
        yield line, gldv2_path(root, image_id), landmark  # type: ignore[arg-type]


def scene_label(source: Path) -> str:
    """The landmark of a scene folder: a kapture session is labelled by the folder holding
    it (SCENE/mapping -> SCENE), an image folder by its own name."""
    return source.parent.name if (source / "sensors").is_dir() else source.name


def scene_images(source: Path) -> list[Path]:
    """The images of a kapture session (sensors/records_data) or an image folder, sorted."""
    folder = source / "sensors" / "records_data" if (source / "sensors").is_dir() else source
    if not folder.is_dir():
        raise InputError(f"scene {source} is neither a kapture session nor an image folder")
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)


def scenes_training_set(sources: list[Path]) -> TrainingSet:
    """A training set with one landmark per scene folder (see :func:`scene_label`)."""
    pairs: list[tuple[Path, str]] = []
    for source in sources:
        images = scene_images(Path(source))
        if not images:
            raise InputError(f"scene {source} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        pairs += [(image.resolve(), scene_label(Path(source))) for image in images]
    return _training_set(pairs, "the scenes given")


def write_plain_csv(training_set: TrainingSet, path: Path) -> None:
    """The set as a plain ``path,landmark_id`` CSV (absolute paths), read back by
    :func:`read_training_csv`."""
    with Path(path).open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(PLAIN_HEADER)
        for image, label in zip(training_set.paths, training_set.labels, strict=True):
            writer.writerow([str(image), training_set.landmarks[label]])


class ImageStore:
    """Training images read once and kept downscaled (longer side ``max_side``) when the set
    is small enough to hold, else read from disk each time."""

    def __init__(self, paths: list[Path], max_side: int, keep_in_memory: bool) -> None:
        self.paths = paths
        self.max_side = max_side
        self._kept: dict[int, np.ndarray] | None = {} if keep_in_memory else None

    def __getitem__(self, index: int) -> np.ndarray:
        if self._kept is not None and index in self._kept:
            return self._kept[index]
        image = resize_to_max_size(read_image(self.paths[index]), self.max_side)[0]
        if self._kept is not None:
            self._kept[index] = image
        return image


@dataclass(frozen=True)
class Augmentation:
    """Random resized crop (area share and aspect ranges as torchvision's defaults, but a
    wider area range), horizontal flip, colour jitter (brightness, contrast, saturation)."""

    size: int
    min_area: float = 0.25
    jitter: float = 0.3

    def __call__(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """An (size, size, 3) float32 RGB crop in [0, 1], every choice drawn from ``rng``."""
        crop = self._crop(image, rng)
        out = cv2.resize(crop, (self.size, self.size), interpolation=cv2.INTER_AREA)
        if rng.random() < 0.5:
            out = out[:, ::-1]
        return self._colour(out.astype(np.float32) / 255.0, rng)

    def _crop(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        height, width = image.shape[:2]
        for _ in range(10):
            area = height * width * rng.uniform(self.min_area, 1.0)
            aspect = math.exp(rng.uniform(math.log(3 / 4), math.log(4 / 3)))
            w, h = round(math.sqrt(area * aspect)), round(math.sqrt(area / aspect))
            if 0 < w <= width and 0 < h <= height:
                x, y = rng.integers(0, width - w + 1), rng.integers(0, height - h + 1)
                return image[y:y + h, x:x + w]
        side = min(height, width)  # fall back to the central square
        y, x = (height - side) // 2, (width - side) // 2
        return image[y:y + side, x:x + side]

    def _colour(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        brightness, contrast, saturation = rng.uniform(1 - self.jitter, 1 + self.jitter, 3)
        image = image * brightness
        image = (image - image.mean()) * contrast + image.mean()
        grey = image @ np.array([0.299, 0.587, 0.114], np.float32)
        image = (image - grey[..., None]) * saturation + grey[..., None]
        return np.clip(image, 0.0, 1.0).astype(np.float32)


def batch_tensor(images: list[np.ndarray]) -> torch.Tensor:
    """(B, 3, S, S) float32 from (S, S, 3) float32 arrays."""
    return torch.from_numpy(np.ascontiguousarray(np.stack(images))).permute(0, 3, 1, 2)
