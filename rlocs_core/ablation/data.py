"""Datasets bound on the command line (``--data NAME=PATH``) and their layout.

A dataset directory holds a kapture ``mapping/`` session and query sessions beside it
(``query/`` by default; the synthetic street has ``query_day/`` and ``query_night/``). The
ground truth of query session ``Q`` is ``ground_truth/Q/trajectories.txt``, or, for the
default ``query`` session, ``ground_truth/trajectories.txt`` (the Strecha layout). A
dataset with a query session and no such file keeps its query poses hidden (Aachen, InLoc):
its cells write the benchmark site's submission file instead of a number.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from rlocs_core.errors import InputError
from rlocs_core.io.sessions import IMAGES_DIR

MAPPING = "mapping"
GROUND_TRUTH = "ground_truth"
TRAJECTORIES = "trajectories.txt"
DEFAULT_QUERY = "query"


@dataclass(frozen=True)
class QuerySource:
    """One query session of one dataset directory, with its ground truth if public."""

    dataset: Path
    query_dir: Path
    ground_truth: Path | None

    @property
    def mapping_dir(self) -> Path:
        return self.dataset / MAPPING

    @property
    def hidden(self) -> bool:
        return self.ground_truth is None


def parse_bindings(values: list[str]) -> dict[str, list[Path]]:
    """``NAME=PATH`` strings; a name given several times pools its directories."""
    bindings: dict[str, list[Path]] = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not name or not path:
            raise InputError(f"--data {value!r}: write it as NAME=PATH, e.g. "
                             "--data strecha=../shared/datasets/strecha/fountain-P11")
        directory = Path(path)
        if not directory.is_dir():
            raise InputError(f"--data {value}: {directory} is not a directory; give a "
                             "dataset directory (docs/ablation.md)")
        bindings.setdefault(name, []).append(directory)
    return bindings


def query_source(dataset: Path, query: str, where: str) -> QuerySource:
    """The query session ``query`` of ``dataset``; ``where`` names the column for errors."""
    if not (dataset / MAPPING).is_dir():
        raise InputError(f"{where}: {dataset / MAPPING} is not a directory; a localization "
                         "dataset holds a kapture mapping/ session (docs/ablation.md)")
    query_dir = dataset / query
    if not (query_dir / "sensors").is_dir():
        raise InputError(f"{where}: {query_dir} is not a kapture query session (no sensors/); "
                         f"set the column's query: to a session folder of {dataset}")
    candidates = [dataset / GROUND_TRUTH / query / TRAJECTORIES]
    if query == DEFAULT_QUERY:
        candidates.append(dataset / GROUND_TRUTH / TRAJECTORIES)
    truth = next((path for path in candidates if path.is_file()), None)
    return QuerySource(dataset, query_dir, truth)


def session_identity(session: Path) -> str:
    """A digest of a kapture session as found on disk: its text files' bytes and each image's
    name, size and modification time (an edited image is another image)."""
    digest = hashlib.sha256(str(session.resolve()).encode())
    for path in sorted(session.rglob("*")):
        if not path.is_file():
            continue
        relative = path.relative_to(session)
        if path.suffix == ".txt" and IMAGES_DIR not in relative.parents:
            digest.update(f"{relative}\0".encode() + path.read_bytes())
        else:
            stat = path.stat()
            digest.update(f"{relative}|{stat.st_size}|{stat.st_mtime_ns}\0".encode())
    return digest.hexdigest()
