"""Tables of segmentation results in the shape of the paper's Table 2: one row per segmenter
configuration, its switched modules as check marks, mIoU and milliseconds per image."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import Any

from rlocs_core.segmentation.labels import CITYSCAPES_TRAIN_NAMES

# Parameters that say where and how a plugin runs, not what it computes: not in the table.
_RUNTIME = {"download", "weights", "device", "threads"}


@dataclass(frozen=True)
class SegmentationRow:
    """The evaluation of one segmenter configuration on one dataset."""

    label: str
    plugin: str
    params: dict[str, Any]
    num_images: int
    mean_iou: float
    pixel_accuracy: float
    iou: tuple[float, ...]  # per train id, NaN for classes absent from truth and prediction
    seconds_per_image: float
    seconds_per_1024x512: float | None
    cpu_seconds_per_1024x512: float | None = None  # all threads: robust to a busy machine
    defaults: dict[str, Any] = field(default_factory=dict)

    def modules(self) -> dict[str, bool]:
        """The boolean parameters (a network's switchable modules: Table 2's columns)."""
        return {k: v for k, v in self.params.items() if isinstance(v, bool)
                and k not in _RUNTIME}

    def other_params(self) -> dict[str, Any]:
        """Non-boolean parameters that differ from the plugin's defaults."""
        return {k: v for k, v in self.params.items() if not isinstance(v, bool)
                and k not in _RUNTIME and k in self.defaults and self.defaults[k] != v}

    def to_json(self) -> dict[str, Any]:
        return {
            "label": self.label, "plugin": self.plugin, "params": self.params,
            "num_images": self.num_images, "mean_iou": _finite(self.mean_iou),
            "pixel_accuracy": _finite(self.pixel_accuracy),
            "iou_per_class": {name: _finite(value)
                              for name, value in zip(CITYSCAPES_TRAIN_NAMES, self.iou,
                                                     strict=True)},
            "seconds_per_image": self.seconds_per_image,
            "seconds_per_1024x512": self.seconds_per_1024x512,
            "cpu_seconds_per_1024x512": self.cpu_seconds_per_1024x512,
        }


def _finite(value: float) -> float | None:
    return None if math.isnan(value) else value


def _module_columns(rows: list[SegmentationRow]) -> list[str]:
    columns: list[str] = []
    for row in rows:
        columns += [name for name in row.modules() if name not in columns]
    return columns


def _percent(value: float) -> str:
    return "-" if math.isnan(value) else f"{100 * value:.1f}"


def _milliseconds(seconds: float | None) -> str:
    return "-" if seconds is None else f"{1000 * seconds:.0f}"


def table_cells(rows: list[SegmentationRow]) -> list[list[str]]:
    """Header and one line per row: segmenter, module check marks, other params, mIoU (%),
    pixel accuracy (%), ms per 1024x512 image, images."""
    modules = _module_columns(rows)
    header = ["segmenter", *modules, "params", "mIoU (%)", "pixel acc (%)",
              "ms/1024x512", "images"]
    lines = [header]
    for row in rows:
        marks = ["✓" if row.modules().get(m) else "-" if m in row.modules() else ""
                 for m in modules]
        params = " ".join(f"{k}={v}" for k, v in row.other_params().items()) or "-"
        lines.append([row.label, *marks, params, _percent(row.mean_iou),
                      _percent(row.pixel_accuracy), _milliseconds(row.seconds_per_1024x512),
                      str(row.num_images)])
    return lines


def format_table(rows: list[SegmentationRow]) -> str:
    """The Table 2 summary, then IoU (%) per class with one column per row."""
    summary = _aligned(table_cells(rows))
    per_class = [["class", *(row.label for row in rows)]]
    per_class += [[name, *(_percent(row.iou[i]) for row in rows)]
                  for i, name in enumerate(CITYSCAPES_TRAIN_NAMES)]
    return f"{summary}\n\n{_aligned(per_class)}"


def _aligned(lines: list[list[str]]) -> str:
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                               for i, (cell, w) in enumerate(zip(line, widths, strict=True)))
                     .rstrip() for line in lines)


def table_csv(rows: list[SegmentationRow]) -> str:
    """The summary columns followed by one IoU (%) column per class."""
    lines = table_cells(rows)
    lines[0] += [f"IoU {name} (%)" for name in CITYSCAPES_TRAIN_NAMES]
    for line, row in zip(lines[1:], rows, strict=True):
        line += [_percent(value) for value in row.iou]
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(lines)
    return buffer.getvalue()
