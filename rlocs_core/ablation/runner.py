"""Runs a plan's cells in order, each written atomically to OUT/cells/<id>.json with the digest
of its inputs; a later run skips every cell whose file holds the same digest and status ok or
submitted, and reruns the others (failed, changed or never finished).

OUT/journal.jsonl gets one line per event (start, cell done or skipped, end), appended as it
happens, so a killed run leaves a record of how far it came.
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from rlocs_core import __version__
from rlocs_core.ablation.cells import evaluator_for
from rlocs_core.ablation.evaluator import FAILED, Outcome
from rlocs_core.ablation.plan import Cell, Plan
from rlocs_core.ablation.workspace import Workspace
from rlocs_core.errors import RlocsError
from rlocs_core.execution.outputs import strict_json, write_json
from rlocs_core.registry.digests import json_digest

CELLS = "cells"
JOURNAL = "journal.jsonl"


@dataclass
class CellRecord:
    """A finished cell as stored in OUT/cells/<id>.json."""

    id: str
    row: str
    column: str
    digest: str
    outcome: Outcome
    seconds: float
    recipes: list[str]

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "outcome": asdict(self.outcome)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CellRecord:
        return cls(**{**data, "outcome": Outcome(**data["outcome"])})


def run_plan(plan: Plan, out: Path, workspace: Workspace, show_progress: bool
             ) -> dict[str, CellRecord]:
    """Every cell of ``plan``, computed or read back; OUT/cells and the journal updated."""
    evaluator = evaluator_for(plan.spec.metric.kind)
    (out / CELLS).mkdir(parents=True, exist_ok=True)
    journal(out, "start", cells=len(plan.cells), spec=str(plan.spec_path))
    records: dict[str, CellRecord] = {}
    progress = tqdm(plan.cells, desc="cells", unit="cell", disable=not show_progress)
    for cell in progress:
        progress.set_postfix_str(cell.id)
        record, event = _cell(plan, cell, workspace, out, evaluator)
        records[cell.id] = record
        journal(out, event, cell=cell.id, status=record.outcome.status,
                seconds=round(record.seconds, 3))
    journal(out, "end", **asdict(workspace.counters))
    return records


def _cell(plan: Plan, cell: Cell, workspace: Workspace, out: Path, evaluator: Any
          ) -> tuple[CellRecord, str]:
    """The cell's record and the journal event: ``skipped`` (found done) or ``done``."""
    if cell.row in plan.row_errors:  # nothing can run: reported afresh every time
        return _failed(plan, cell, plan.row_errors[cell.row]), "done"
    try:
        digest = _digest(plan, cell, workspace, evaluator)
    except Exception as error:  # e.g. a column's query session missing in one dataset
        return _failed(plan, cell, failure_reason(error)), "done"
    previous = _read_cell(out, cell)
    if previous and previous.digest == digest and previous.outcome.status != FAILED:
        return previous, "skipped"
    record = _evaluate_cell(plan, cell, workspace, out, evaluator, digest)
    write_json(out / CELLS / f"{cell.id}.json", record.to_json())
    return record, "done"


def _digest(plan: Plan, cell: Cell, workspace: Workspace, evaluator: Any) -> str:
    """The digest of everything the cell's result depends on."""
    return json_digest({"inputs": evaluator.inputs(plan, cell, workspace),
                        "row": plan.row(cell).model_dump(),
                        "column": plan.column(cell).model_dump(),
                        "metric": plan.spec.metric.model_dump(), "rlocs": __version__})


def _failed(plan: Plan, cell: Cell, reason: str) -> CellRecord:
    """A cell that failed before it could run (not stored: it is tried again next time)."""
    return CellRecord(cell.id, plan.row(cell).key, plan.column(cell).key, "",
                      Outcome(FAILED, reason=" ".join(reason.split())), 0.0, [])


def _evaluate_cell(plan: Plan, cell: Cell, workspace: Workspace, out: Path, evaluator: Any,
                   digest: str) -> CellRecord:
    start = time.perf_counter()
    try:
        outcome = evaluator.evaluate(plan, cell, workspace, out)
    except KeyboardInterrupt:
        raise
    except Exception as error:  # one cell's failure must not stop the table
        outcome = Outcome(FAILED, reason=failure_reason(error))
    recipes = [json_digest(plan.snapshot(cell.row, d)) for d in plan.datasets(cell)]
    return CellRecord(cell.id, plan.row(cell).key, plan.column(cell).key, digest, outcome,
                      time.perf_counter() - start, recipes)


def failure_reason(error: Exception) -> str:
    """A user error's own message; anything else with its type and where it was raised."""
    if isinstance(error, RlocsError) or type(error).__name__ == "CellFailure":
        return " ".join(str(error).split())
    frame = traceback.extract_tb(error.__traceback__)[-1] if error.__traceback__ else None
    where = f" at {Path(frame.filename).name}:{frame.lineno}" if frame else ""
    return f"{type(error).__name__}: {error}{where}"


def _read_cell(out: Path, cell: Cell) -> CellRecord | None:
    path = out / CELLS / f"{cell.id}.json"
    if not path.is_file():
        return None
    try:
        return CellRecord.from_json(json.loads(path.read_text()))
    except (ValueError, TypeError, KeyError):  # an older or damaged record: rerun the cell
        return None


def journal(out: Path, event: str, **fields: Any) -> None:
    """Append one event to OUT/journal.jsonl (flushed, so a kill keeps it)."""
    with open(out / JOURNAL, "a") as file:
        file.write(strict_json({"time": time.time(), "event": event, **fields}) + "\n")
        file.flush()
