"""Revisited Oxford 5k / Paris 6k (Radenović et al. 2018) for retrieval evaluation.

Reads the revisitop layout, ``SRC/jpg/<name>.jpg`` and ``SRC/gnd_roxford5k.pkl`` (or
``gnd_rparis6k.pkl``): a pickled dict with ``imlist`` (database names), ``qimlist`` (query
names) and ``gnd``, one dict per query with ``bbx`` [x1, y1, x2, y2] and the ``easy``,
``hard`` and ``junk`` index lists into ``imlist``. Writes

```
OUT/jpg/<name>.jpg            linked or copied, database and query images
OUT/database.txt              one database image file per line, in imlist order
OUT/queries.txt               IMAGE X1 Y1 X2 Y2 per line, in qimlist order (the query boxes)
OUT/gnd_<dataset>.pkl         the ground truth, unchanged
OUT/rlocs_dataset.json        counts and file names
```
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from rlocs_core import __version__
from rlocs_core.errors import InputError
from rlocs_core.execution.outputs import OutputKind, atomic_directory, write_json, write_text
from rlocs_core.importers.layout import METADATA, transfer_files
from rlocs_core.importers.sources import require_dir, require_file
from rlocs_core.io.names import check_name, inside
from rlocs_core.retrieval.revisited import unpickle_ground_truth

EXTENSION = ".jpg"
PROTOCOL_KEYS = ("easy", "hard", "junk")


def read_ground_truth(path: Path) -> dict[str, Any]:
    """The gnd pickle, checked against the revisitop structure. It is unpickled by the
    retrieval evaluation's restricted unpickler: a pickle can run any code it names, and
    ``rlocs import`` reads files downloaded from elsewhere."""
    gnd = unpickle_ground_truth(path)
    if not isinstance(gnd, dict) or not {"imlist", "qimlist", "gnd"} <= set(gnd):
        raise InputError(f"{path} is not a revisitop ground truth: expected a dict with "
                         "imlist, qimlist and gnd")
    if len(gnd["gnd"]) != len(gnd["qimlist"]):
        raise InputError(f"{path}: gnd has {len(gnd['gnd'])} entries for "
                         f"{len(gnd['qimlist'])} queries")
    for number, entry in enumerate(gnd["gnd"]):
        missing = [k for k in ("bbx", *PROTOCOL_KEYS) if not isinstance(entry, dict)
                   or k not in entry]
        if missing or len(entry["bbx"]) != 4:
            raise InputError(f"{path}: query {number} ({gnd['qimlist'][number]}) lacks "
                             f"{', '.join(missing) or 'a 4-value bbx'}")
        if any(not 0 <= i < len(gnd["imlist"]) for k in PROTOCOL_KEYS for i in entry[k]):
            raise InputError(f"{path}: query {number} has an index outside imlist")
    for key in ("imlist", "qimlist"):
        for number, name in enumerate(gnd[key]):
            check_name(name, f"{path}: {key}[{number}]")
    return gnd


def import_revisited(dataset: str, src: Path, out: Path, copy: bool,
                     show_progress: bool) -> Path:
    """The ``roxford5k`` / ``rparis6k`` importer (see the module docstring)."""
    src = Path(src)
    gnd_name = f"gnd_{dataset}.pkl"
    gnd_path = require_file(src, gnd_name, "the revisited ground truth, from revisitop's "
                            "download (data/datasets/<dataset>/)")
    gnd = read_ground_truth(gnd_path)
    images = require_dir(src, "jpg", "the dataset's images (extract its .tgz there)")
    names = list(dict.fromkeys([*gnd["imlist"], *gnd["qimlist"]]))
    for name in names:
        require_file(images, f"{name}{EXTENSION}", f"an image {gnd_name} lists")
    with atomic_directory(Path(out), [src], kind=OutputKind.DATASET) as staging:
        transfer_files([(images / f"{n}{EXTENSION}", inside(staging / "jpg", f"{n}{EXTENSION}"))
                        for n in names], copy, show_progress, "images")
        write_text(staging / "database.txt",
                   "".join(f"{n}{EXTENSION}\n" for n in gnd["imlist"]))
        write_text(staging / "queries.txt", "".join(
            f"{n}{EXTENSION} " + " ".join(f"{float(v):g}" for v in entry["bbx"]) + "\n"
            for n, entry in zip(gnd["qimlist"], gnd["gnd"], strict=True)))
        shutil.copyfile(gnd_path, staging / gnd_name)
        write_json(staging / METADATA, {
            "layout_version": 1, "kind": "retrieval", "dataset": dataset,
            "rlocs_version": __version__, "source": str(src.resolve()),
            "images": "copied" if copy else "linked", "num_database": len(gnd["imlist"]),
            "num_query": len(gnd["qimlist"]), "ground_truth": gnd_name,
        })
    return Path(out)
