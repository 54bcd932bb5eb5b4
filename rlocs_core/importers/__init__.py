"""Dataset importers: what users download, in each dataset's own layout, to rlocs' layout.

Localization datasets become ``OUT/mapping``, ``OUT/query`` (kapture sessions) and
``OUT/ground_truth/trajectories.txt`` where the query poses are public (see
:mod:`.layout`); segmentation and retrieval datasets keep their own layout, normalised.
Every output carries ``OUT/rlocs_dataset.json``. docs/importers.md has the details.

Each importer's module is imported when it runs: `rlocs --help` lists the datasets without
waiting for kapture, PIL and pycolmap.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rlocs_core.errors import InputError

#: each localization dataset's importer: (module of this package, function)
LOCALIZATION_IMPORTERS: dict[str, tuple[str, str]] = {
    "aachen": ("aachen", "import_aachen"),
    "inloc": ("inloc", "import_inloc"),
    "cambridge": ("cambridge", "import_cambridge"),
    "7scenes": ("seven_scenes", "import_7scenes"),
    "colmap": ("colmap_model", "import_colmap"),
}
#: the retrieval datasets of importers/revisited.py
REVISITED = ("roxford5k", "rparis6k")
DATASETS = (*LOCALIZATION_IMPORTERS, "cityscapes", *REVISITED)

__all__ = ["DATASETS", "ImportOptions", "import_dataset"]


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
        from rlocs_core.importers.layout import write_localization_dataset

        module, function = LOCALIZATION_IMPORTERS[dataset]
        importer = getattr(importlib.import_module(f"rlocs_core.importers.{module}"), function)
        return write_localization_dataset(importer(src, options), out, [src], copy,
                                          show_progress)
    if dataset == "cityscapes":
        from rlocs_core.importers.cityscapes import import_cityscapes

        return import_cityscapes(src, out, options, copy, show_progress)
    if dataset in REVISITED:
        from rlocs_core.importers.revisited import import_revisited

        return import_revisited(dataset, src, out, copy, show_progress)
    raise InputError(f"unknown dataset {dataset!r}; choose one of {', '.join(DATASETS)}")
