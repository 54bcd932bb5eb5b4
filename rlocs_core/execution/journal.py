"""An append-only JSON-lines journal of finished work, so that a killed run resumes.

Each line is one entry: ``{"run": ..., "key": ..., "payload": ..., "checksum": ...}``.
``run`` is the digest of everything the results depend on (recipe, map, plugin sources),
``key`` names the unit of work, ``checksum`` is the SHA-256 of the other three fields as
canonical JSON. A line that does not parse or fails its checksum (a truncated last line after
a kill, a damaged file) is reported with a ``DamagedCacheWarning`` and its work is done again;
entries of another run are dropped. Appends go through one ``write`` and an ``fsync``, so a
kill (or a power cut) loses at most the entry being written.
"""

from __future__ import annotations

import json
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from rlocs_core.errors import DamagedCacheWarning, OutputError
from rlocs_core.execution.outputs import strict_json, write_text
from rlocs_core.registry.digests import json_digest


class Journal:
    """The entries of one run (``run_digest``) in the file ``path``."""

    def __init__(self, path: Path, run_digest: str) -> None:
        self.path = Path(path)
        self.run_digest = run_digest

    def load(self) -> dict[str, Any]:
        """The payload of every sound entry of this run by key (a later entry of a key wins).

        The file is then rewritten with exactly those entries, so damaged lines and other
        runs' entries are gone before anything is appended."""
        if not self.path.is_file():
            return {}
        entries: dict[str, dict[str, Any]] = {}
        foreign = 0
        for number, line in enumerate(self.path.read_text(errors="replace").splitlines(), 1):
            entry = self._parse(number, line)
            if entry is None:
                continue
            if entry["run"] != self.run_digest:
                foreign += 1
                continue
            entries[entry["key"]] = entry
        if foreign:
            print(f"rlocs: {self.path}: {foreign} entries were written for another recipe, map "
                  "or version; their work is done again", file=sys.stderr)
        self._rewrite(list(entries.values()))
        return {key: entry["payload"] for key, entry in entries.items()}

    def _parse(self, number: int, line: str) -> dict[str, Any] | None:
        """The entry on line ``number``, or None (blank, or damaged: then reported)."""
        if not line.strip():
            return None
        key = "?"
        try:
            entry = json.loads(line)
            key = entry.get("key", "?") if isinstance(entry, dict) else "?"
            body = {name: entry[name] for name in ("run", "key", "payload")}
            if entry.get("checksum") != json_digest(body):
                raise ValueError("checksum mismatch")
            if not isinstance(body["key"], str):
                raise ValueError("the key is not a string")
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            warnings.warn(f"journal {self.path} line {number} (entry {key!r}) is damaged "
                          f"({error}); doing its work again", DamagedCacheWarning, stacklevel=3)
            return None
        return body

    def append(self, key: str, payload: Any) -> None:
        """Add one finished unit of work."""
        body = {"run": self.run_digest, "key": key, "payload": payload}
        line = strict_json({**body, "checksum": json_digest(body)}) + "\n"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            descriptor = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(descriptor, line.encode())
                os.fsync(descriptor)
            finally:
                os.close(descriptor)
        except OSError as error:
            raise OutputError(f"cannot write the journal {self.path}: {error.strerror}; "
                              "check that its directory is writable") from None

    def remove(self) -> None:
        """Delete the journal (its run is complete)."""
        self.path.unlink(missing_ok=True)

    def _rewrite(self, entries: list[dict[str, Any]]) -> None:
        if not entries:
            self.remove()
            return
        write_text(self.path, "".join(
            strict_json({**entry, "checksum": json_digest(entry)}) + "\n" for entry in entries))
