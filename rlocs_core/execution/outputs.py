"""Outputs appear whole or not at all: built under a temporary name, renamed when complete.

Every output directory carries a ``.rlocs-output`` marker that records its kind (``map``,
``dataset``, ...). rlocs replaces a directory only if it is new, empty or marked as an output
of the same kind, and never one that holds an input or the current directory: an output
directory is replaced as a whole, so anything else in it would be lost. A run killed while it
builds or swaps an output leaves staging directories named by its pid; the next run that
writes beside them finishes the swap or removes them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Any

from rlocs_core.errors import OutputError

MARKER = ".rlocs-output"
MARKER_TEXT = ("This directory was written by rlocs, which replaces it as a whole when it is "
               "given again as an output.\n")


class OutputKind(StrEnum):
    """What an output directory holds, recorded in its marker: rlocs replaces an output
    only with one of the same kind (``rlocs map a/mapping b`` never deletes an import)."""

    DATASET = "dataset"  # rlocs import
    SYNTHETIC_SCENE = "synthetic-scene"
    NIGHT_SESSION = "night-session"
    COMBINED_DATASET = "combined-dataset"
    MAP = "map"
    LOCALIZATION = "localization"
    RUN = "run"
    ABLATION = "ablation"
    SEGMENTATION_EVALUATION = "segmentation-evaluation"
    SEGMENTATION_TRAINING = "segmentation-training"
    RETRIEVAL_TRAINING = "retrieval-training"


# Staging and swap names of atomic_directory: .NAME.tmp-PID (being built), .NAME.old-PID
# (the previous NAME, during the swap). html_report/discover.py knows the first.
_STAGING = re.compile(r"^\.(?P<name>.+)\.(?P<stage>tmp|old)-(?P<pid>\d+)$")


def marker_text(kind: OutputKind) -> str:
    """The marker of an output of ``kind`` (``map``, ``dataset``...), written by this host."""
    return f"{MARKER_TEXT}kind: {kind.value}\nhost: {socket.gethostname()}\n"


def write_marker(directory: Path, kind: OutputKind) -> None:
    """Mark ``directory`` as an rlocs output of ``kind``."""
    (Path(directory) / MARKER).write_text(marker_text(kind))


def marker_fields(directory: Path) -> dict[str, str] | None:
    """The ``key: value`` lines of ``directory``'s marker ({} for a marker that has none);
    None where there is no marker."""
    try:
        text = (Path(directory) / MARKER).read_text(errors="replace")
    except OSError:
        return None
    pairs = (line.split(": ", 1) for line in text.splitlines() if ": " in line)
    return {key.strip(): value.strip() for key, value in pairs}


def check_marker_kind(directory: Path, kind: OutputKind, where: str,
                      unkinded: bool = False) -> None:
    """A marked ``directory`` may be replaced (or written into) only by an output of its
    own kind; ``where`` names it in the ``OutputError``. ``unkinded``: a marker without a
    kind is accepted (for outputs written into and resumed, never replaced as a whole)."""
    found = (marker_fields(directory) or {}).get("kind")
    if found is None and unkinded:
        return
    if found is None:
        # A marker from before kinds were recorded: it may hold any output (a dataset as
        # well as a map), so it is refused rather than guessed.
        raise OutputError(f"{where} was written by an earlier version of rlocs, whose marker "
                          f"{MARKER} does not say what it holds; remove it, or name another "
                          "directory")
    if found != kind.value:
        raise OutputError(f"{where} holds another kind of rlocs output ({found}, not "
                          f"{kind.value}); "
                          "rlocs replaces an output only with one of its kind: name another "
                          "directory")


def check_output_directory(final: Path, inputs: Iterable[Path] = (), *, kind: OutputKind,
                           unkinded: bool = False) -> Path:
    """``final`` resolved, if rlocs may replace it with an output of ``kind``; otherwise an
    ``OutputError``.

    ``inputs`` are the files and directories the command reads: none may lie in ``final``.
    A swap into ``final`` that a killed run left half done is finished first, and staging
    directories of dead processes beside it are removed (``recover_staging``). ``unkinded``
    as for ``check_marker_kind``.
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
    recover_staging(resolved.parent)
    if resolved.exists() and not resolved.is_dir():
        raise OutputError(f"{where} is a file; name a directory")
    if resolved.is_dir() and not (resolved / MARKER).is_file() and any(resolved.iterdir()):
        raise OutputError(f"{where} exists and is not an earlier rlocs output (it has no "
                          f"{MARKER}); rlocs would replace it as a whole: remove it or name "
                          "another directory")
    if (resolved / MARKER).is_file():
        check_marker_kind(resolved, kind, where, unkinded)
    return resolved


@contextmanager
def atomic_directory(final: Path, inputs: Iterable[Path] = (), *,
                     kind: OutputKind) -> Iterator[Path]:
    """Yield a temporary sibling of ``final``, marked as an output of ``kind``; on success
    it replaces ``final``.

    ``final`` must pass ``check_output_directory`` (with the command's ``inputs``). On any
    error the temporary directory is removed and ``final`` is left as it was. The staging
    directory's name carries the pid, so a later run can tell a dead process's leftovers.
    """
    final = check_output_directory(final, inputs, kind=kind)
    staging = final.parent / f".{final.name}.tmp-{os.getpid()}"
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        write_marker(staging, kind)
    except OSError as error:
        shutil.rmtree(staging, ignore_errors=True)
        raise OutputError(f"cannot write the output directory {final}: {error.strerror}") from None
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    # A kill between these renames leaves .NAME.old-PID and a complete .NAME.tmp-PID:
    # recover_staging finishes the swap.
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


def recover_staging(parent: Path) -> None:
    """Finish the swaps dead rlocs processes left half done in ``parent``, and remove their
    staging directories.

    Only a process of this host that no longer runs counts as dead. A ``.NAME.old-PID``
    means NAME's swap was interrupted: a missing NAME gets the complete ``.NAME.tmp-PID``
    (or, if that is gone too, its previous self back), and the old one is removed; any other
    ``.NAME.tmp-PID`` is an unfinished build, removed.
    """
    try:
        entries = sorted(parent.iterdir())
    except OSError:
        return
    found = [(entry, match) for entry in entries
             if (match := _STAGING.match(entry.name)) and _is_staging(entry)]
    for entry, match in sorted(found, key=lambda item: item[1]["stage"] != "old"):
        if not entry.is_dir() or not _abandoned(parent, match["name"], int(match["pid"])):
            continue
        final = parent / match["name"]
        if match["stage"] == "old" and not final.exists():
            staging = parent / f".{match['name']}.tmp-{match['pid']}"
            os.replace(staging if staging.is_dir() else entry, final)
        shutil.rmtree(entry, ignore_errors=True)


def _is_staging(entry: Path) -> bool:
    """A directory rlocs staged: marked (its marker is written first), or still empty."""
    try:
        return entry.is_dir() and ((entry / MARKER).is_file() or not any(entry.iterdir()))
    except OSError:
        return False


def _abandoned(parent: Path, name: str, pid: int) -> bool:
    """Whether the staging of ``name`` by ``pid`` belongs to a dead process of this host
    (the host is in the marker that was written into the staging directory first)."""
    if pid == os.getpid():
        return False
    staging, final = parent / f".{name}.tmp-{pid}", parent / name
    fields = marker_fields(staging if staging.is_dir() else final) or {}
    if fields.get("host", socket.gethostname()) != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # e.g. PermissionError: it runs, under another user
        return False
    return False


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
