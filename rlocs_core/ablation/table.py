"""The table of an ablation in the paper's layout: built once from the cell records, then
written as terminal text, Markdown, CSV, JSON and LaTeX. The best value of each column
(each threshold of a recall column) is marked bold; ties as displayed are all bold."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import yaml

from rlocs_core.ablation.evaluator import OK
from rlocs_core.ablation.plan import Plan
from rlocs_core.ablation.runner import CellRecord
from rlocs_core.ablation.spec import ColumnSpec
from rlocs_core.execution.outputs import strict_json
from rlocs_core.registry.digests import json_digest

FORMATS = {"recall": ".1f", "map": ".1f", "miou": ".1f", "ms": ".1f",
           "median_position_error_m": ".3f", "median_rotation_error_deg": ".2f",
           "seconds_per_query": ".3f"}
UNITS = {"map": "mAP (%)", "miou": "mIoU (%)", "ms": "Time (ms)",
         "median_position_error_m": "median position (m)",
         "median_rotation_error_deg": "median rotation (°)", "seconds_per_query": "s / query"}
ANSI_BOLD, ANSI_RESET = "\033[1m", "\033[0m"


@dataclass
class Entry:
    """One cell as shown: its parts (text, best) or a status word with a note number."""

    status: str
    parts: list[tuple[str, bool]] = field(default_factory=list)
    note: int | None = None


@dataclass
class Column:
    id: str
    label: str
    group: str | None
    unit: str
    quantity: str


@dataclass
class Table:
    title: str
    mirrors: str
    columns: list[Column]
    rows: list[tuple[str, str, list[Entry]]]  # (row id, label, entries)
    notes: list[str]
    recipes: dict[str, dict[str, Any]]  # digest -> resolved recipe snapshot
    row_recipes: dict[str, list[str]]  # row id -> digests
    records: dict[str, CellRecord]


def build_table(plan: Plan, records: dict[str, CellRecord]) -> Table:
    spec = plan.spec
    columns = [_column(spec, spec.columns[c], c) for c in plan.columns]
    notes: list[str] = []
    grid: list[list[Entry]] = [[] for _ in spec.rows]
    for cell in plan.cells:
        record = records[cell.id]
        entry = Entry(record.outcome.status)
        if record.outcome.status == OK:
            value = record.outcome.values.get(spec.quantity(plan.column(cell)))
            entry.parts = [(text, False) for text in _texts(value, columns[len(grid[cell.row])])]
        else:
            notes.append(f"{plan.row(cell).display} × {_title(columns[len(grid[cell.row])])}: "
                         f"{record.outcome.reason}")
            entry.note = len(notes)
        grid[cell.row].append(entry)
    for index, c in enumerate(plan.columns):
        _mark_best([row[index] for row in grid], spec.higher_is_better(spec.columns[c]))
    recipes, row_recipes = _recipes(plan)
    notes += [f"column left out: {text}" for text in plan.skipped_columns]
    return Table(spec.title or spec.name, spec.mirrors, columns,
                 [(row.key, row.display, grid[i]) for i, row in enumerate(spec.rows)],
                 notes, recipes, row_recipes, records)


def _column(spec: Any, column: ColumnSpec, index: int) -> Column:
    quantity = spec.quantity(column)
    if quantity == "recall":
        unit = "/".join(f"({m:g}m, {d:g}°)" for m, d in spec.thresholds(column))
    else:
        unit = UNITS[quantity]
    if column.protocol:
        unit = f"{column.protocol.capitalize()} {unit}"
    return Column(column.key, column.label, column.group, unit, quantity)


def _title(column: Column) -> str:
    return f"{column.group} {column.label}" if column.group else column.label


def _texts(value: Any, column: Column) -> list[str]:
    values = value if isinstance(value, list) else [value]
    return ["-" if v is None else format(v, FORMATS[column.quantity]) for v in values]


def _mark_best(entries: list[Entry], higher: bool) -> None:
    ok = [e for e in entries if e.status == OK and e.parts]
    if not ok:
        return
    for part in range(max(len(e.parts) for e in ok)):
        numbers = [float(e.parts[part][0]) for e in ok
                   if part < len(e.parts) and e.parts[part][0] != "-"]
        if not numbers:
            continue
        best = max(numbers) if higher else min(numbers)
        for e in ok:
            if part < len(e.parts) and e.parts[part][0] != "-" and float(e.parts[part][0]) == best:
                e.parts[part] = (e.parts[part][0], True)


def _recipes(plan: Plan) -> tuple[dict[str, dict[str, Any]], dict[str, list[str]]]:
    recipes: dict[str, dict[str, Any]] = {}
    row_recipes: dict[str, list[str]] = {}
    datasets = sorted({d for c in plan.columns for d in plan.bindings[plan.spec.columns[c].data]})
    for r, row in enumerate(plan.spec.rows):
        digests = []
        for dataset in datasets:
            snapshot = plan.snapshot(r, dataset)
            if snapshot is None:  # the row's recipe did not load: its cells say why
                continue
            digest = json_digest(snapshot)
            recipes[digest] = snapshot
            if digest not in digests:
                digests.append(digest)
        row_recipes[row.key] = digests
    return recipes, row_recipes


def _entry_text(entry: Entry, bold: Callable[[str], str]) -> str:
    if entry.status != OK:
        return f"{entry.status} [{entry.note}]"
    return " / ".join(bold(text) if best else text for text, best in entry.parts)


def _visible_width(text: str) -> int:
    return len(re.sub(r"\033\[[0-9;]*m", "", text))


def render_text(table: Table, ansi: bool) -> str:
    """The table for a terminal: ANSI bold where ``ansi``, else ``**best**``."""
    bold = (lambda t: f"{ANSI_BOLD}{t}{ANSI_RESET}") if ansi else (lambda t: f"**{t}**")
    groups = [c.group if i == 0 or c.group != table.columns[i - 1].group else ""
              for i, c in enumerate(table.columns)]
    header = [["", *[g or "" for g in groups]],
              ["Methods", *[c.label for c in table.columns]],
              ["", *[c.unit for c in table.columns]]]
    body = [[label, *[_entry_text(e, bold) for e in entries]] for _, label, entries in table.rows]
    lines = _aligned([*header, None, *body])
    title = f"{table.title}" + (f"  (shape of {table.mirrors})" if table.mirrors else "")
    return "\n".join([title, *lines, *_note_lines(table)])


def _aligned(rows: list[list[str] | None]) -> list[str]:
    real = [r for r in rows if r is not None]
    widths = [max(_visible_width(r[i]) for r in real) for i in range(len(real[0]))]
    lines = []
    for row in rows:
        if row is None:
            lines.append("  ".join("-" * w for w in widths))
            continue
        cells = [text + " " * (width - _visible_width(text)) for text, width in zip(row, widths,
                                                                                  strict=True)]
        lines.append("  ".join(cells).rstrip())
    return lines


def _note_lines(table: Table) -> list[str]:
    return [f"[{i}] {note}" if not note.startswith("column left out") else note
            for i, note in enumerate(table.notes, 1)]


def render_markdown(table: Table) -> str:
    def head(c: Column) -> str:
        return f"{_title(c)}<br>{c.unit}".replace("|", r"\|")

    lines = [f"### {table.title}", ""]
    if table.mirrors:
        lines += [f"Shape of {table.mirrors}.", ""]
    lines.append("| Methods | " + " | ".join(head(c) for c in table.columns) + " |")
    lines.append("|---|" + "---|" * len(table.columns))
    for _, label, entries in table.rows:
        cells = [_entry_text(e, lambda t: f"**{t}**") for e in entries]
        lines.append(f"| {label.replace('|', chr(92) + '|')} | " + " | ".join(cells) + " |")
    lines += ["", *_note_lines(table), "", "#### Resolved recipes", ""]
    for row_id, digests in table.row_recipes.items():
        for digest in digests:
            snapshot = yaml.safe_dump(table.recipes[digest], sort_keys=False)
            lines += [f"<details><summary>{row_id} (sha256 {digest[:12]})</summary>", "",
                      "```yaml", snapshot.rstrip(), "```", "</details>", ""]
    return "\n".join(lines)


def render_csv(table: Table) -> str:
    """One line per value (a recall cell has one per threshold), with the resolved recipe."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["row", "row_label", "column", "column_label", "quantity", "part", "value",
                     "best", "status", "reason", "recipe_sha256", "recipe"])
    for row_id, label, entries in table.rows:
        digests = table.row_recipes[row_id]
        digest = digests[0] if digests else ""
        recipe = (strict_json(table.recipes[digest], sort_keys=True, separators=(",", ":"))
                  if digest else "")
        for column, entry in zip(table.columns, entries, strict=True):
            record = table.records[f"{row_id}--{column.id}"]
            parts = entry.parts or [("", False)]
            units = column.unit.split("/") if column.quantity == "recall" else [column.unit]
            for index, (text, best) in enumerate(parts):
                writer.writerow([row_id, label, column.id, _title(column), column.quantity,
                                 units[index] if index < len(units) else "", text, int(best),
                                 entry.status, record.outcome.reason, digest, recipe])
    return buffer.getvalue()


def render_json(table: Table, extra: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": table.title, "mirrors": table.mirrors,
        "columns": [c.__dict__ for c in table.columns],
        "rows": [{"id": row_id, "label": label, "recipes": table.row_recipes[row_id],
                  "cells": {c.id: {"status": e.status, "text": [t for t, _ in e.parts],
                                   "best": [b for _, b in e.parts], "note": e.note,
                                   **table.records[f"{row_id}--{c.id}"].to_json()}
                            for c, e in zip(table.columns, entries, strict=True)}}
                 for row_id, label, entries in table.rows],
        "notes": table.notes, "recipes": table.recipes, **extra,
    }


_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
                  "}": r"\}", "°": r"$^\circ$", "×": r"$\times$", "~": r"\textasciitilde{}"}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(char, char) for char in text)


def render_latex(table: Table) -> str:
    """A booktabs table; the resolved recipes follow as comments."""
    n = len(table.columns)
    lines = [r"\begin{table}[htbp]", r"\centering",
             rf"\caption{{{latex_escape(table.title)}}}", rf"\begin{{tabular}}{{l{'c' * n}}}",
             r"\toprule"]
    groups = _group_spans(table.columns)
    if any(group for group, _ in groups):
        lines.append(" & ".join(["", *(rf"\multicolumn{{{span}}}{{c}}{{{latex_escape(g or '')}}}"
                                       for g, span in groups)]) + r" \\")
    lines.append(" & ".join(["Methods", *(latex_escape(c.label) for c in table.columns)]) + r" \\")
    lines.append(" & ".join(["", *(latex_escape(c.unit) for c in table.columns)]) + r" \\")
    lines.append(r"\midrule")
    for _, label, entries in table.rows:
        cells = [latex_escape(_entry_text(e, lambda t: "\0" + t + "\1")) for e in entries]
        cells = [c.replace("\0", r"\textbf{").replace("\1", "}") for c in cells]
        lines.append(" & ".join([latex_escape(label), *cells]) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    lines += [f"% [{i}] {note}" for i, note in enumerate(table.notes, 1)]
    for row_id, digests in table.row_recipes.items():
        for digest in digests:
            lines.append(f"% recipe {row_id} sha256 {digest}: "
                         + strict_json(table.recipes[digest], sort_keys=True))
    return "\n".join(lines) + "\n"


def _group_spans(columns: list[Column]) -> list[tuple[str | None, int]]:
    spans: list[tuple[str | None, int]] = []
    for column in columns:
        if spans and spans[-1][0] == column.group:
            spans[-1] = (column.group, spans[-1][1] + 1)
        else:
            spans.append((column.group, 1))
    return spans
