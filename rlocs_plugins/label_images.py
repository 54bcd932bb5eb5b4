"""A segmenter that reads the per-image label images a dataset comes with.

The synthetic street writes ``<scene>/annotations/<session>/<stem>.labels.png`` (the default
pattern); Cityscapes ships ``gtFine/<split>/<city>/<city_stem>_gtFine_labelTrainIds.png``
beside ``leftImg8bit/<split>/<city>/<city_stem>_leftImg8bit.png``: with the root
``gtFine/<split>`` and the images named ``<city>/...``, use
``pattern: "{dir}{city_stem}_gtFine_labelTrainIds.png"``.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath
from typing import ClassVar

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from rlocs_core.errors import InputError
from rlocs_core.interfaces import Segmenter

CITYSCAPES_IMAGE_SUFFIX = "_leftImg8bit"
PLACEHOLDERS = ("name", "dir", "stem", "city_stem")


def placeholder_values(name: str) -> dict[str, str]:
    """The values ``pattern`` may use for the image record name ``name``.

    ``{name}`` the record name itself (``frankfurt/frankfurt_000000_000294_leftImg8bit.png``),
    ``{dir}`` its folder with a trailing slash, empty when it has none (``frankfurt/``),
    ``{stem}`` its file name without extension (``frankfurt_000000_000294_leftImg8bit``),
    ``{city_stem}`` the stem without Cityscapes' ``_leftImg8bit`` (``frankfurt_000000_000294``).
    """
    path = PurePosixPath(name)
    folder = str(path.parent)
    stem = path.stem
    return {
        "name": name,
        "dir": "" if folder == "." else f"{folder}/",
        "stem": stem,
        "city_stem": stem.removesuffix(CITYSCAPES_IMAGE_SUFFIX),
    }


class LabelImagesParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    roots: list[Path] = Field(
        min_length=1, description="directories searched, in order, for each image's label file"
    )
    pattern: str = Field(
        "{stem}.labels.png",
        description="label file name, relative to a root, from the image record name; "
        f"placeholders {', '.join('{' + p + '}' for p in PLACEHOLDERS)} "
        "(Cityscapes: {dir}{city_stem}_gtFine_labelTrainIds.png)",
    )

    @field_validator("pattern")
    @classmethod
    def _known_placeholders(cls, pattern: str) -> str:
        try:
            pattern.format(**placeholder_values("a/b.png"))
        except (KeyError, IndexError, ValueError) as error:
            raise ValueError(
                f"pattern {pattern!r} uses an unknown placeholder or bad braces ({error}); "
                f"allowed: {', '.join('{' + p + '}' for p in PLACEHOLDERS)}"
            ) from None
        return pattern


class LabelImages(Segmenter):
    """Labels read from single-channel label PNGs (Cityscapes train ids), found by name."""

    name = "label_images"
    Params = LabelImagesParams
    label_space: ClassVar[str] = "cityscapes_train_ids"
    # Contract tests build plugins with default params; this one needs a dataset's files.
    needs_dataset_files: ClassVar[bool] = True

    def segment(self, image: np.ndarray) -> np.ndarray:
        raise InputError(
            "segmenter label_images reads the label file of an image by its record name, so "
            "it cannot label pixels alone; call segment_named(name, image)"
        )

    def segment_named(self, name: str, image: np.ndarray) -> np.ndarray:
        """The (H, W) int32 labels of image ``name``, read from its label file."""
        path = self.label_path(name)
        labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if labels is None:
            raise InputError(f"label file {path} of image {name} cannot be read as an image")
        if labels.ndim != 2 or labels.dtype.kind not in "iu":
            raise InputError(
                f"label file {path} of image {name} must be one channel of integer labels, "
                f"got shape {labels.shape} and type {labels.dtype}"
            )
        if labels.shape != image.shape[:2]:
            raise InputError(
                f"label file {path} is {labels.shape[1]}x{labels.shape[0]} but image {name} is "
                f"{image.shape[1]}x{image.shape[0]} (width x height); they must be the same size"
            )
        return labels.astype(np.int32)

    def label_path(self, name: str) -> Path:
        """The first ``root / pattern`` that exists for image ``name``."""
        relative = self.params.pattern.format(**placeholder_values(name))
        for root in self.params.roots:
            candidate = Path(root) / relative
            if candidate.is_file():
                return candidate
        roots = ", ".join(str(root) for root in self.params.roots)
        raise InputError(
            f"no label file for image {name}: {relative!r} (pattern {self.params.pattern!r}) "
            f"is in none of the roots searched: {roots}; set segmenter.params.roots and pattern"
        )
