"""The `rlocs report` handler."""

from __future__ import annotations

from typing import Any

from rlocs_core.errors import OutputError, RecipeError
from rlocs_core.html_report import write_report


def command_report(args: Any) -> None:
    if args.queries < 0:
        raise RecipeError(f"--queries must be 0 or more, got {args.queries}")
    if args.out is not None and args.out.is_dir():
        raise OutputError(f"--out {args.out} is a directory; name the HTML file to write")
    target = write_report(args.run_dir, args.out, args.queries, show_progress=not args.quiet)
    print(f"report in {target}")
