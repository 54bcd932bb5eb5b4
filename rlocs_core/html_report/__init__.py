"""`rlocs report RUN_DIR`: one static HTML page about a run directory (docs/report.md).

``discover`` finds the runs and their inputs, ``analysis`` evaluates them and reads the map,
``figures`` draws the plots (matplotlib, Agg), ``page`` assembles the self-contained HTML.
"""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from rlocs_core.execution.outputs import write_text
from rlocs_core.html_report.analysis import analyse
from rlocs_core.html_report.discover import discover
from rlocs_core.html_report.page import render_page

__all__ = ["write_report"]

REPORT_NAME = "report.html"


def write_report(run_dir: Path, out: Path | None = None, num_queries: int = 3,
                 show_progress: bool = True) -> Path:
    """Write the report of ``run_dir`` to ``out`` (default ``RUN_DIR/report.html``)."""
    entries = discover(Path(run_dir))
    runs = [analyse(entry) for entry in tqdm(entries, desc="runs", unit="run", leave=False,
                                              disable=not show_progress)]
    html = render_page(Path(run_dir), runs, num_queries)
    target = Path(out) if out is not None else Path(run_dir) / REPORT_NAME
    target.parent.mkdir(parents=True, exist_ok=True)
    write_text(target, html)
    return target
