"""The local features of a loaded map's images, read from the map directory when asked.

A city-scale map holds more descriptors than a device has memory (5k images of 4k SIFT
features are 10 GB of float32), while one query touches few of them: the retrieved
candidates' features (Modules II-III) and the descriptors of the points near the pose
(Module IV). So a loaded map keeps only keypoint counts and scores in memory, reads an
image's features when a stage asks for them (keeping the most recent few), and gathers single
descriptor rows through a memory map. The operating system's page cache, not the process,
holds what is read often.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rlocs_core.features import Features

#: The descriptor storage types a map may use; float16 halves disk and page-cache use.
DESCRIPTOR_DTYPES = ("float32", "float16")
#: Images whose whole features a loaded map keeps decoded (a query's candidates and more).
IMAGES_KEPT = 32


@dataclass(frozen=True)
class FeatureFiles:
    """Where one image's features lie and what the map knows of them without reading."""

    keypoints: Path
    descriptors: Path
    count: int
    image_size: tuple[int, int]


@dataclass(frozen=True, eq=False)
class KeypointParts:
    """The parts of a map's features made of parts (``Features.part``): per image the part
    of each keypoint, and the parts' descriptor widths."""

    part: dict[str, np.ndarray]
    widths: tuple[int, ...]


class MapFeatures(Mapping[str, Features]):
    """``Mapping[image name, Features]`` over a map's feature files, float32 on access.
    Scores and parts, being small, are held in memory.

    Safe to use from several threads (the service's pool shares one map).
    """

    def __init__(self, files: dict[str, FeatureFiles], scores: dict[str, np.ndarray],
                 dimension: int, dtype: np.dtype, parts: KeypointParts | None = None,
                 images_kept: int = IMAGES_KEPT) -> None:
        self._files = files
        self._scores = scores
        self.parts = parts
        self.dimension = dimension
        self.dtype = np.dtype(dtype)
        self._kept: OrderedDict[str, Features] = OrderedDict()
        self._images_kept = images_kept
        self._lock = threading.Lock()

    def __getitem__(self, name: str) -> Features:
        with self._lock:
            if name in self._kept:
                self._kept.move_to_end(name)
                return self._kept[name]
        features = self._read(name)
        with self._lock:
            self._kept[name] = features
            while len(self._kept) > self._images_kept:
                self._kept.popitem(last=False)
        return features

    def __iter__(self) -> Iterator[str]:
        return iter(self._files)

    def __len__(self) -> int:
        return len(self._files)

    @property
    def kept_images(self) -> list[str]:
        """The images whose features are decoded in memory now, least recent first."""
        with self._lock:
            return list(self._kept)

    def count(self, name: str) -> int:
        """The number of keypoints of image ``name``, without reading its files."""
        return self._files[name].count

    def part_of(self, name: str) -> np.ndarray | None:
        """The part of each keypoint of image ``name`` (None for features without parts),
        without reading its files."""
        return None if self.parts is None else self.parts.part[name]

    def descriptor_rows(self, name: str, rows: np.ndarray) -> np.ndarray:
        """(len(rows), D) float32: rows of image ``name``'s descriptors, read alone."""
        with self._lock:
            kept = self._kept.get(name)
        if kept is not None:
            return kept.descriptors[rows]
        files = self._files[name]
        if files.count == 0:
            return np.zeros((0, self.dimension), np.float32)
        mapped = np.memmap(files.descriptors, self.dtype, "r", shape=(files.count, self.dimension))
        return np.asarray(mapped[rows], np.float32)

    def _read(self, name: str) -> Features:
        files = self._files[name]
        keypoints = np.fromfile(files.keypoints, np.float32).reshape(files.count, 2)
        descriptors = np.fromfile(files.descriptors, self.dtype).reshape(
            files.count, self.dimension).astype(np.float32, copy=False)
        return Features(keypoints, self._scores[name], descriptors, image_size=files.image_size,
                        part=self.part_of(name),
                        part_widths=None if self.parts is None else self.parts.widths)


def feature_dimension(features: Mapping[str, Features]) -> int:
    """The descriptor size of a map's features (0 for a map without images)."""
    if isinstance(features, MapFeatures):
        return features.dimension
    first = next(iter(features.values()), None)
    return first.dimension if first is not None else 0


def descriptors_at(features: Mapping[str, Features], names: Sequence[str],
                   image_index: np.ndarray, keypoint_index: np.ndarray) -> np.ndarray:
    """(M, D) float32: descriptor ``keypoint_index[m]`` of image ``names[image_index[m]]``."""
    out = np.empty((len(image_index), feature_dimension(features)), np.float32)
    for i, rows in _by_image(image_index, len(names)):
        out[rows] = _rows(features, names[i], keypoint_index[rows])
    return out


def parts_at(features: Mapping[str, Features], names: Sequence[str],
             image_index: np.ndarray, keypoint_index: np.ndarray) -> np.ndarray | None:
    """(M,) the part of keypoint ``keypoint_index[m]`` of image ``names[image_index[m]]``;
    None for features without parts."""
    part_of = (features.part_of if isinstance(features, MapFeatures)
               else lambda name: features[name].part)
    if not names or part_of(names[0]) is None:
        return None
    out = np.empty(len(image_index), np.int64)
    for i, rows in _by_image(image_index, len(names)):
        out[rows] = part_of(names[i])[keypoint_index[rows]]
    return out


def _by_image(image_index: np.ndarray, num_images: int) -> Iterator[tuple[int, np.ndarray]]:
    """(image i, the positions m where ``image_index[m] == i``) for every image present."""
    order = np.argsort(image_index, kind="stable")
    bounds = np.searchsorted(image_index[order], np.arange(num_images + 1))
    for i in np.flatnonzero(np.diff(bounds)):
        yield int(i), order[bounds[i] : bounds[i + 1]]


def _rows(features: Mapping[str, Features], name: str, rows: np.ndarray) -> np.ndarray:
    if isinstance(features, MapFeatures):
        return features.descriptor_rows(name, rows)
    return features[name].descriptors[rows]
