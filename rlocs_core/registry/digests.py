"""Content digests: of files (weights, images) and of the source that defines a plugin,
shared by the feature cache, the weights handling and the ablation plan."""

from __future__ import annotations

import hashlib
import inspect
from pathlib import Path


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
