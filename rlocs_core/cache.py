"""Cache of local features under a key of (image file, plugin, params), so re-runs resume."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rlocs_core.features import DescriptorMetric, Features


def default_cache_dir() -> Path:
    """``$RLOCS_CACHE``, else ``$XDG_CACHE_HOME/rlocs``, else ``~/.cache/rlocs``."""
    if "RLOCS_CACHE" in os.environ:
        return Path(os.environ["RLOCS_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "rlocs"


class FeatureCache:
    """Features of one extractor configuration; ``None`` root disables caching."""

    def __init__(self, root: Path | None, identity: dict[str, Any]) -> None:
        digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:20]
        self.directory = None if root is None else Path(root) / identity["plugin"] / digest

    def _entry(self, image_path: Path) -> Path | None:
        if self.directory is None:
            return None
        stat = image_path.stat()
        # Path, size and modification time: an edited image is a different image.
        key = f"{image_path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"
        return self.directory / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"

    def load(self, image_path: Path) -> Features | None:
        entry = self._entry(image_path)
        if entry is None or not entry.is_file():
            return None
        try:
            with np.load(entry) as data:
                return Features(data["keypoints"], data["scores"], data["descriptors"],
                                DescriptorMetric(str(data["metric"])))
        except (OSError, ValueError, KeyError):
            return None  # a damaged entry is recomputed, not trusted

    def store(self, image_path: Path, features: Features) -> None:
        entry = self._entry(image_path)
        if entry is None:
            return
        entry.parent.mkdir(parents=True, exist_ok=True)
        temporary = entry.with_name(f".{entry.stem}.tmp-{os.getpid()}.npz")
        np.savez(temporary, keypoints=features.keypoints, scores=features.scores,
                 descriptors=features.descriptors, metric=features.metric.value)
        os.replace(temporary, entry)
