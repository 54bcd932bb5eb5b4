"""kapture features configs (``keypoints.txt``, ``descriptors.txt``, ``global_features.txt``),
read as data.

kapture's own readers (``kapture.io.csv.*_config_from_file``, and ``keypoints_from_dir``,
``descriptors_from_dir``, ``global_features_from_dir`` and ``kapture_from_dir``, which call
them) pass the dtype field to ``eval``: a config whose dtype is
``__import__("os").system(...) or float32`` runs that code. Every rlocs reader of these
files goes through :func:`read_feature_config` instead, which only looks the dtype up in an
allow-list.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import kapture.io.csv as kcsv
import numpy as np

# The fields of each config, as kapture writes them (its header line).
KEYPOINTS_FIELDS = ("name", "dtype", "dsize")
DESCRIPTORS_FIELDS = ("name", "dtype", "dsize", "keypoints_type", "metric_type")
GLOBAL_FEATURES_FIELDS = ("name", "dtype", "dsize", "metric_type")


@dataclass(frozen=True)
class FeatureConfig:
    """One features config: its fields as text, and the dtype and size they declare."""

    fields: tuple[str, ...]
    dtype: np.dtype
    dsize: int


def read_feature_config(path: Path, fields: Sequence[str], dtypes: Sequence[str]
                        ) -> FeatureConfig:
    """The config at ``path``, with ``len(fields)`` fields, a dtype named in ``dtypes``
    (numpy names as kapture writes them, e.g. ``float32``) and a positive size.

    Raises ``ValueError`` saying what is wrong (callers add the file's role and the fix),
    ``OSError`` when the file cannot be read. Never evaluates any field."""
    with open(path) as file:
        lines = list(kcsv.table_from_file(file))
    if len(lines) != 1:
        raise ValueError(f"expected one line `{', '.join(fields)}`, found {len(lines)}")
    (line,) = lines
    if len(line) != len(fields):
        raise ValueError(f"expected the {len(fields)} fields `{', '.join(fields)}`, found "
                         f"{len(line)}: {', '.join(line)}")
    dtype, dsize = line[1], line[2]
    if dtype not in dtypes:
        raise ValueError(f"dtype {dtype!r} is not one of {', '.join(dtypes)}")
    if not (dsize.isascii() and dsize.isdigit()) or int(dsize) < 1:
        raise ValueError(f"dsize {dsize!r} is not a positive whole number")
    return FeatureConfig(tuple(line), np.dtype(dtype), int(dsize))
