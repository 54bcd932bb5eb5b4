"""InLoc, from the kapture release of the dataset (the layout kapture's documentation gives).

```
SRC/mapping/sensors/{sensors.txt, records_camera.txt, trajectories.txt}
SRC/mapping/sensors/records_data/DUC1/..., DUC2/...     the cutouts (cutouts.tar.gz)
SRC/query/sensors/{sensors.txt, records_camera.txt}
SRC/query/sensors/records_data/iphone7/...              the queries (iphone7.tar.gz)
```
The original release stores each cutout with a per-pixel scan (``*.jpg.mat``: RGBcut,
XYZcut) and per-scan alignments, but documents no camera pose per cutout; kapture's release
carries those poses, so that is what this importer reads. Query poses are hidden: results go
to the benchmark site, one line per query named by its file name (``IMG_0731.JPG``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rlocs_core.importers.layout import ImportedImage, LocalizationDataset, ltvl_submission
from rlocs_core.importers.sources import require_dir
from rlocs_core.io.sessions import read_session

# InLoc's own thresholds (the benchmark's DUC1 / DUC2 columns).
THRESHOLDS = [[0.25, 10.0], [0.5, 10.0], [5.0, 10.0]]


def import_inloc(src: Path, options: Any) -> LocalizationDataset:
    """The ``inloc`` importer (see the module docstring)."""
    src = Path(src)
    sessions = {}
    for name in ("mapping", "query"):
        root = require_dir(src, name, "the kapture release of InLoc has mapping/ and query/ "
                           "(see docs/importers.md)")
        session = read_session(root, require_poses=name == "mapping")
        sessions[name] = [ImportedImage(i.name, i.path, i.camera, session.poses.get(i.name))
                          for i in session.images]
    metadata = {"source": str(src.resolve()), "thresholds": THRESHOLDS,
                "submission": ltvl_submission("InLoc", "basename")}
    return LocalizationDataset("inloc", sessions["mapping"], sessions["query"],
                               hidden_query_poses=True, metadata=metadata)
