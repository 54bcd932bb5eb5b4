"""Segmentation cells: the row's segmenter on a Cityscapes-layout directory (or a synthetic
street), mIoU over the 19 classes and milliseconds per 1024x512 image, computed by
``rlocs_core.segmentation.evaluate`` once per (segmenter, dataset, split) and shared by the
mIoU and time columns.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from rlocs_core.ablation.evaluator import OK, CellEvaluator, CellFailure, Outcome
from rlocs_core.ablation.plan import Cell, Plan, mapping_part
from rlocs_core.ablation.workspace import Workspace
from rlocs_core.config.recipe import Recipe
from rlocs_core.registry.digests import json_digest
from rlocs_core.segmentation.evaluate import Candidate, evaluate_segmentation

DEFAULT_SPLIT = "val"


class SegmentationMiou(CellEvaluator):
    kind = "segmentation_miou"

    def inputs(self, plan: Plan, cell: Cell, workspace: Workspace) -> dict[str, Any]:
        return {"evaluations": [self._key(plan, cell, d, workspace) for d in plan.datasets(cell)]}

    def evaluate(self, plan: Plan, cell: Cell, workspace: Workspace, out: Path) -> Outcome:
        if len(plan.datasets(cell)) != 1:
            raise CellFailure("a segmentation column takes one dataset directory")
        dataset = plan.datasets(cell)[0]
        recipe = plan.recipe(cell.row, dataset)
        if recipe.segmenter is None:
            raise CellFailure(f"recipe {recipe.name} has no segmenter: to evaluate")
        split = plan.column(cell).split or DEFAULT_SPLIT
        result = workspace.cached("segmentation", self._key(plan, cell, dataset, workspace),
                                  lambda: _evaluate(recipe, dataset, split,
                                                    workspace.show_progress))
        return Outcome(OK, {"miou": result["miou"], "ms": result["ms"]}, details=result)

    @staticmethod
    def _key(plan: Plan, cell: Cell, dataset: Path, workspace: Workspace) -> str:
        part = mapping_part(plan.recipe(cell.row, dataset), plan.registry)["segmenter"]
        return json_digest({"segmenter": part, "dataset": workspace.identity(dataset),
                            "split": plan.column(cell).split or DEFAULT_SPLIT})


def _evaluate(recipe: Recipe, dataset: Path, split: str, show_progress: bool
              ) -> dict[str, Any]:
    segmenter = recipe.segmenter
    assert segmenter is not None
    row = evaluate_segmentation([Candidate(recipe.name, segmenter.plugin, segmenter.params)],
                                dataset, split, show_progress=show_progress)[0]
    seconds = row.seconds_per_1024x512
    return {"miou": None if math.isnan(row.mean_iou) else 100.0 * row.mean_iou,
            "ms": 1000.0 * (seconds if seconds is not None else row.seconds_per_image),
            "timing": "1024x512" if seconds is not None else "per image, own size",
            "num_images": row.num_images, "pixel_accuracy": row.pixel_accuracy}
