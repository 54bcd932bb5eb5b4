"""Evaluation against ground-truth poses, as in the Long-Term Visual Localization benchmark."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rlocs_core.errors import InputError
from rlocs_core.geometry import Pose, position_error, rotation_error_deg
from rlocs_core.io.sessions import RecordKey


@dataclass(frozen=True)
class QueryError:
    """One query's errors; infinite when it has no pose (so it fails every threshold)."""

    name: str
    localized: bool
    position_error_m: float
    rotation_error_deg: float

    def to_json(self) -> dict[str, Any]:
        """The errors as JSON: ``null`` where infinite, since JSON has no infinity."""
        return {"name": self.name, "localized": self.localized,
                "position_error_m": _finite_or_none(self.position_error_m),
                "rotation_error_deg": _finite_or_none(self.rotation_error_deg)}


@dataclass(frozen=True)
class Evaluation:
    """Recall at each (metres, degrees) threshold over all queries; medians over localized."""

    thresholds: list[tuple[float, float]]
    recall: list[float]
    num_queries: int
    num_localized: int
    median_position_error_m: float | None
    median_rotation_error_deg: float | None
    per_query: list[QueryError]

    def row(self) -> str:
        """The paper's table cell: ``r1 / r2 / r3`` in percent."""
        return " / ".join(f"{value:.1f}" for value in self.recall)

    def header(self) -> str:
        return " / ".join(f"({m:g}m, {d:g}°)" for m, d in self.thresholds)

    def to_json(self) -> dict[str, Any]:
        return {
            "thresholds": [list(t) for t in self.thresholds],
            "recall": self.recall,
            "num_queries": self.num_queries,
            "num_localized": self.num_localized,
            "median_position_error_m": self.median_position_error_m,
            "median_rotation_error_deg": self.median_rotation_error_deg,
            "per_query": [q.to_json() for q in self.per_query],
        }

    def to_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["name", "localized", "position_error_m", "rotation_error_deg"])
        for q in self.per_query:
            writer.writerow([q.name, int(q.localized), f"{q.position_error_m:.6f}",
                             f"{q.rotation_error_deg:.6f}"])
        return buffer.getvalue()


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def evaluate(
    estimates: dict[RecordKey, Pose], truth: dict[RecordKey, Pose], names: dict[RecordKey, str],
    thresholds: list[tuple[float, float]],
) -> Evaluation:
    """Compare estimated and true poses keyed alike; a query with no estimate is a failure."""
    if not truth:
        raise InputError("the ground truth holds no poses; nothing to evaluate")
    unknown = sorted(set(estimates) - set(truth))
    if unknown:
        raise InputError(
            f"{len(unknown)} estimated poses have no ground truth, e.g. {unknown[0]}; "
            "evaluate against the ground truth of the same query session"
        )
    per_query = []
    for key in sorted(truth):
        name = names.get(key, f"{key[0]}/{key[1]}")
        if key in estimates:
            per_query.append(QueryError(name, True, position_error(estimates[key], truth[key]),
                                        rotation_error_deg(estimates[key], truth[key])))
        else:
            per_query.append(QueryError(name, False, float("inf"), float("inf")))
    position = np.array([q.position_error_m for q in per_query])
    rotation = np.array([q.rotation_error_deg for q in per_query])
    recall = [
        float(100.0 * np.mean((position <= metres) & (rotation <= degrees)))
        for metres, degrees in thresholds
    ]
    localized = [q for q in per_query if q.localized]
    return Evaluation(
        thresholds=[(float(m), float(d)) for m, d in thresholds],
        recall=recall,
        num_queries=len(per_query),
        num_localized=len(localized),
        median_position_error_m=(
            float(np.median([q.position_error_m for q in localized])) if localized else None
        ),
        median_rotation_error_deg=(
            float(np.median([q.rotation_error_deg for q in localized])) if localized else None
        ),
        per_query=per_query,
    )
