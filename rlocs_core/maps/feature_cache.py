"""Cache of local features, so re-runs resume.

An entry is keyed by the image file (path, size, modification time) and by everything the
features depend on: the plugin, its package and version, its params, a digest of the
source of its module (an edited plugin in a checkout keeps its version number) and the
identity of its weights, and by the entries' own format. Entries carry a checksum; a
damaged one is recomputed, with a ``DamagedCacheWarning``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rlocs_core.errors import CacheUnavailableWarning, DamagedCacheWarning
from rlocs_core.features import DescriptorMetric, Features
from rlocs_core.interfaces import Plugin
from rlocs_core.registry.digests import source_digest

_ARRAYS = ("keypoints", "scores", "descriptors")
# The arrays of features made of parts (``Features.part``), stored where they are set.
_PART_ARRAYS = ("part", "part_widths")
# Part of every entry's key: 2 added the part arrays, so entries of 1 are never read.
CACHE_FORMAT = 2


def default_cache_dir() -> Path:
    """``$RLOCS_CACHE``, else ``$XDG_CACHE_HOME/rlocs``, else ``~/.cache/rlocs``."""
    if "RLOCS_CACHE" in os.environ:
        return Path(os.environ["RLOCS_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "rlocs"


def feature_cache_identity(plugin: Plugin, identity: dict[str, Any]) -> dict[str, Any]:
    """The key of ``plugin``'s cache entries: its recorded ``identity`` (plugin, package,
    version, params) plus the digest of its source and its weights identity."""
    return {**identity, "source": source_digest(type(plugin)),
            "weights": plugin.weights_identity()}


def _checksum(arrays: dict[str, np.ndarray], metric: str) -> str:
    digest = hashlib.sha256(metric.encode())
    for name in (*_ARRAYS, *_PART_ARRAYS):
        if name not in arrays:
            continue
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{array.dtype.str}|{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


class FeatureCache:
    """Features of one extractor configuration; ``None`` root disables caching."""

    def __init__(self, root: Path | None, identity: dict[str, Any]) -> None:
        key = {"cache_format": CACHE_FORMAT, **identity}
        digest = hashlib.sha256(
            json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:20]
        self.directory = None if root is None else Path(root) / identity["plugin"] / digest
        # False once a store failed: the entries already there are still read.
        self.writable = True

    @classmethod
    def for_plugin(cls, root: Path | None, plugin: Plugin, identity: dict[str, Any]
                   ) -> FeatureCache:
        """The cache of ``plugin`` with its recorded ``identity`` (``feature_cache_identity``)."""
        return cls(root, feature_cache_identity(plugin, identity))

    def _entry(self, image_path: Path) -> Path | None:
        if self.directory is None:
            return None
        stat = image_path.stat()
        # Path, size and modification time: an edited image is a different image.
        key = f"{image_path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"
        return self.directory / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"

    def load(self, image_path: Path) -> Features | None:
        """The cached features of the image, or None (absent, or damaged: then removed)."""
        entry = self._entry(image_path)
        if entry is None or not entry.is_file():
            return None
        try:
            with np.load(entry) as data:
                names = [*_ARRAYS, *(name for name in _PART_ARRAYS if name in data.files)]
                arrays = {name: data[name] for name in names}
                metric, checksum = str(data["metric"]), str(data["checksum"])
            if checksum != _checksum(arrays, metric):
                raise ValueError("checksum mismatch")
            widths = arrays.get("part_widths")
            return Features(*(arrays[name] for name in _ARRAYS), DescriptorMetric(metric),
                            part=arrays.get("part"),
                            part_widths=None if widths is None else tuple(widths.tolist()))
        except Exception as error:  # zip, numpy and enum errors alike: never trust it
            warnings.warn(f"feature cache entry {entry} for {image_path} is damaged ({error}); "
                          "recomputing it", DamagedCacheWarning, stacklevel=2)
            with contextlib.suppress(OSError):  # a read-only cache keeps it; it is not trusted
                entry.unlink(missing_ok=True)
            return None

    def store(self, image_path: Path, features: Features) -> None:
        """Write the image's features (atomically: a reader never sees half an entry).

        A cache that cannot be written (disk full, read-only) stores nothing more in this
        run, with a ``CacheUnavailableWarning`` (and no temporary file left): it is a
        shortcut, not worth the run.
        """
        entry = self._entry(image_path)
        if entry is None or not self.writable:
            return
        temporary = entry.with_name(f".{entry.stem}.tmp-{os.getpid()}.npz")
        arrays = {"keypoints": features.keypoints, "scores": features.scores,
                  "descriptors": features.descriptors}
        if features.part is not None:
            arrays.update(part=features.part, part_widths=np.asarray(features.part_widths))
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            np.savez(temporary, **arrays, metric=features.metric.value,
                     checksum=_checksum(arrays, features.metric.value))
            os.replace(temporary, entry)
        except OSError as error:
            with contextlib.suppress(OSError):
                temporary.unlink(missing_ok=True)
            warnings.warn(f"feature cache {self.directory} cannot be written ({error}); "
                          "going on without storing features", CacheUnavailableWarning,
                          stacklevel=2)
            self.writable = False
