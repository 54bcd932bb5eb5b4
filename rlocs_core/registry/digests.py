"""Content digests: of files (weights, images) and of the source that defines a plugin,
shared by the feature cache, the weights handling and the ablation plan."""

from __future__ import annotations

import hashlib
import inspect
import json
from pathlib import Path
from typing import Any


def file_digest(path: Path | str) -> str:
    """SHA-256 of a file's bytes (for a plugin's ``weights_identity``)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def source_digest(cls: type) -> str | None:
    """SHA-256 of the source file that defines ``cls``; None where there is none."""
    try:
        source = inspect.getsourcefile(cls)
    except TypeError:  # built-in or compiled
        return None
    return file_digest(source) if source and Path(source).is_file() else None


def json_digest(value: Any) -> str:
    """SHA-256 of ``value`` as canonical JSON (sorted keys, no spaces; others as ``str``)."""
    canonical = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()
