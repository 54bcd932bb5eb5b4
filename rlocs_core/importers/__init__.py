"""Dataset importers: what users download, in each dataset's own layout, to rlocs' layout.

Localization datasets become ``OUT/mapping``, ``OUT/query`` (kapture sessions) and
``OUT/ground_truth/trajectories.txt`` where the query poses are public (see
:mod:`.layout`); segmentation and retrieval datasets keep their own layout, normalised.
Every output carries ``OUT/rlocs_dataset.json``. docs/importers.md has the details.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlocs_core.errors import InputError
from rlocs_core.importers.aachen import import_aachen
from rlocs_core.importers.cambridge import import_cambridge
from rlocs_core.importers.cityscapes import import_cityscapes
from rlocs_core.importers.colmap_model import import_colmap
from rlocs_core.importers.inloc import import_inloc
from rlocs_core.importers.layout import (
    GROUND_TRUTH,
    METADATA,
    LocalizationDataset,
    write_localization_dataset,
)
from rlocs_core.importers.revisited import DATASETS as REVISITED
from rlocs_core.importers.revisited import import_revisited
from rlocs_core.importers.seven_scenes import import_7scenes

LOCALIZATION_IMPORTERS: dict[str, Callable[[Path, Any], LocalizationDataset]] = {
    "aachen": import_aachen,
    "inloc": import_inloc,
    "cambridge": import_cambridge,
    "7scenes": import_7scenes,
    "colmap": import_colmap,
}
DATASETS = (*LOCALIZATION_IMPORTERS, "cityscapes", *REVISITED)

__all__ = ["DATASETS", "GROUND_TRUTH", "METADATA", "ImportOptions", "import_dataset"]


@dataclass
class ImportOptions:
    """The options some importers take (the `rlocs import` flags of the same names)."""

    version: str | None = None  # aachen: "1.0" or "1.1"
    images: str | None = None  # aachen, colmap: image directory relative to SRC
    model: Path | None = None  # colmap: model directory relative to SRC
    queries: Path | None = None  # colmap: query list
    focal: float | None = None  # 7scenes: focal length in pixels
    split: list[str] | None = None  # cityscapes: splits


def import_dataset(dataset: str, src: Path, out: Path, options: Any = None,
                   copy: bool = False, show_progress: bool = True) -> Path:
    """Import ``src`` (``dataset``'s own layout) into ``out``; returns ``out``."""
    src = Path(src)
    options = options or ImportOptions()
    if not src.is_dir():
        raise InputError(f"source directory {src} does not exist; give the folder the "
                         f"{dataset} download was extracted into")
    if dataset in LOCALIZATION_IMPORTERS:
        imported = LOCALIZATION_IMPORTERS[dataset](src, options)
        return write_localization_dataset(imported, out, [src], copy, show_progress)
    if dataset == "cityscapes":
        return import_cityscapes(src, out, options, copy, show_progress)
    if dataset in REVISITED:
        return import_revisited(dataset, src, out, copy, show_progress)
    raise InputError(f"unknown dataset {dataset!r}; choose one of {', '.join(DATASETS)}")
