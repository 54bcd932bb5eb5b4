"""Outputs appear whole or not at all: built under a temporary name, renamed when complete.

Every output directory carries a ``.rlocs-output`` marker. rlocs replaces a directory only if
it is new, empty or marked, and never one that holds an input or the current directory: an
output directory is replaced as a whole, so anything else in it would be lost.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rlocs_core.errors import OutputError

MARKER = ".rlocs-output"
MARKER_TEXT = ("This directory was written by rlocs, which replaces it as a whole when it is "
               "given again as an output.\n")


def check_output_directory(final: Path, inputs: Iterable[Path] = ()) -> Path:
    """``final`` resolved, if rlocs may replace it as a whole; otherwise an ``OutputError``.

    ``inputs`` are the files and directories the command reads: none may lie in ``final``.
    """
    resolved = Path(final).resolve()
    where = f"output directory {final}"
    here = Path.cwd().resolve()
    if resolved == here or resolved in here.parents:
        raise OutputError(f"{where} is the current directory or holds it; rlocs replaces its "
                          "output directory as a whole, so name a new one, e.g. out/run1")
    for source in inputs:
        source_resolved = Path(source).resolve()
        if source_resolved == resolved or resolved in source_resolved.parents:
            raise OutputError(f"{where} holds the input {source}, which replacing it would "
                              "delete; write the output somewhere else")
    if resolved.exists() and not resolved.is_dir():
        raise OutputError(f"{where} is a file; name a directory")
    if resolved.is_dir() and not (resolved / MARKER).is_file() and any(resolved.iterdir()):
        raise OutputError(f"{where} exists and is not an earlier rlocs output (it has no "
                          f"{MARKER}); rlocs would replace it as a whole: remove it or name "
                          "another directory")
    return resolved


@contextmanager
def atomic_directory(final: Path, inputs: Iterable[Path] = ()) -> Iterator[Path]:
    """Yield a temporary sibling of ``final``; on success it replaces ``final``.

    ``final`` must pass ``check_output_directory`` (with the command's ``inputs``). On any
    error the temporary directory is removed and ``final`` is left as it was.
    """
    final = check_output_directory(final, inputs)
    staging = final.parent / f".{final.name}.tmp-{os.getpid()}"
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        (staging / MARKER).write_text(MARKER_TEXT)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        raise OutputError(f"cannot write the output directory {final}: {error.strerror}") from None
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    previous = final.parent / f".{final.name}.old-{os.getpid()}"
    if final.exists():
        os.replace(final, previous)
    os.replace(staging, final)
    shutil.rmtree(previous, ignore_errors=True)


def strict_json(data: Any, **options: Any) -> str:
    """``json.dumps(data, **options)`` that refuses NaN and infinity: JSON (RFC 8259) has
    neither, and Python's ``NaN`` / ``Infinity`` make a file that strict parsers reject.
    Every JSON rlocs writes goes through here; a value that can be infinite is written as
    ``None`` by its ``to_json``."""
    return json.dumps(data, allow_nan=False, **options)


def write_json(path: Path, data: Any) -> None:
    """Write strict JSON through a temporary file, so a reader never sees half of it."""
    try:
        text = strict_json(data, indent=2, sort_keys=False)
    except ValueError as error:  # a NaN or infinity: a bug of the writer, name its file
        raise ValueError(f"{path}: {error}; write None where a value is not finite") from None
    write_text(path, text + "\n")


def write_text(path: Path, text: str) -> None:
    """Write text through a temporary file, so a reader never sees half of it."""
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    temporary.write_text(text)
    os.replace(temporary, path)
