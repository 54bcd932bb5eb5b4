"""The cell evaluator of each metric kind: localization recall here, retrieval mAP and
segmentation mIoU where their modules are installed."""

from __future__ import annotations

import importlib.util

from rlocs_core.ablation.cells_localization import LocalizationRecall
from rlocs_core.ablation.evaluator import CellEvaluator, MissingEvaluator
from rlocs_core.errors import InputError


def module_available(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # its parent package is absent
        return False


def evaluator_for(kind: str) -> CellEvaluator:
    """The evaluator of a metric kind (retrieval and segmentation need their modules)."""
    if kind == LocalizationRecall.kind:
        return LocalizationRecall()
    # Imported when needed: torch and the other kinds' modules are slow to import, and a
    # checkout may lack them.
    if kind == "retrieval_map":
        if not module_available("rlocs_core.retrieval.revisited"):
            return MissingEvaluator(kind, "rlocs_core.retrieval.revisited",
                                    "rlocs evaluate retrieval")
        from rlocs_core.ablation.cells_retrieval import RetrievalMap

        return RetrievalMap()
    if kind == "segmentation_miou":
        if not module_available("rlocs_core.segmentation.evaluate"):
            return MissingEvaluator(kind, "rlocs_core.segmentation.evaluate",
                                    "rlocs evaluate segmentation")
        from rlocs_core.ablation.cells_segmentation import SegmentationMiou

        return SegmentationMiou()
    raise InputError(f"no cell evaluator for metric kind {kind!r}")
