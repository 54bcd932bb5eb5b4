"""Cell evaluators: one per metric kind, behind one interface.

An evaluator gives the digest of a cell's inputs (cheap: file stats and recipe snapshots, no
work) and evaluates the cell. A cell's outcome is ``ok`` with its values, ``submitted`` (the
benchmark keeps its poses hidden: a submission file was written) or ``failed`` with a reason.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from rlocs_core.ablation.plan import Cell, Plan
from rlocs_core.ablation.workspace import Workspace

OK, FAILED, SUBMITTED = "ok", "failed", "submitted"


@dataclass
class Outcome:
    """What a cell came to: its values by quantity, or why there are none."""

    status: str
    values: dict[str, Any] = field(default_factory=dict)
    reason: str = ""
    details: dict[str, Any] = field(default_factory=dict)


class CellFailure(Exception):
    """A cell cannot be evaluated; the message is its reason in the table."""


class CellEvaluator(ABC):
    """Evaluates the cells of one metric kind."""

    kind: ClassVar[str]

    @abstractmethod
    def inputs(self, plan: Plan, cell: Cell, workspace: Workspace) -> dict[str, Any]:
        """Everything the cell's result depends on, as JSON (its digest decides a rerun)."""

    @abstractmethod
    def evaluate(self, plan: Plan, cell: Cell, workspace: Workspace, out: Path) -> Outcome:
        """Run the cell (maps and runs come from ``workspace``); submissions go under ``out``."""


class MissingEvaluator(CellEvaluator):
    """A metric kind whose evaluation module is not installed: each cell fails with why."""

    def __init__(self, kind: str, module: str, command: str) -> None:
        self.kind, self.module, self.command = kind, module, command  # type: ignore[misc]

    def inputs(self, plan: Plan, cell: Cell, workspace: Workspace) -> dict[str, Any]:
        return {"missing": self.module}

    def evaluate(self, plan: Plan, cell: Cell, workspace: Workspace, out: Path) -> Outcome:
        raise CellFailure(f"needs {self.command} ({self.module}), not installed")
