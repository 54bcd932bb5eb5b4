"""The revisited Oxford / Paris retrieval protocol (Radenović et al., CVPR 2018).

Each query's ground truth lists ``easy``, ``hard`` and ``junk`` database images. The three
protocols decide what counts as a positive and what is ignored (junk):

- Easy: positives ``easy``; ignored ``junk`` + ``hard``;
- Medium: positives ``easy`` + ``hard``; ignored ``junk``;
- Hard: positives ``hard``; ignored ``junk`` + ``easy``.

mAP and mP@k follow ``compute_map`` of filipradenovic/revisitop (``python/evaluate.py``):
ignored images are removed from the ranking before positions are counted; AP is the
trapezoidal area under the precision-recall curve, one step of 1/(number of positives) per
positive found; P@k is taken at min(k, position of the last positive found); queries
without positives are left out of the means. A query none of whose positives appears in its
(truncated) ranking gets AP 0 and P@k 0 (the reference fails there).
"""

from __future__ import annotations

import csv
import io
import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from rlocs_core.errors import InputError

KAPPAS = (1, 5, 10)
# protocol -> (ground-truth lists that are positives, lists that are ignored)
PROTOCOLS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "easy": (("easy",), ("junk", "hard")),
    "medium": (("easy", "hard"), ("junk",)),
    "hard": (("hard",), ("junk", "easy")),
}
GROUND_TRUTH_LISTS = ("easy", "hard", "junk")
#: ranked database indices: a (database, queries) array (revisitop) or one list per query
Rankings = np.ndarray | list[np.ndarray]


@dataclass(frozen=True, eq=False)
class RevisitedGroundTruth:
    """A ``gnd_*.pkl`` file: database and query image names, and per query the indices
    (into ``imlist``) of its easy, hard and junk images and its query box."""

    imlist: list[str]
    qimlist: list[str]
    gnd: list[dict[str, np.ndarray]]
    name: str = ""


@dataclass(eq=False)
class ProtocolResult:
    """One protocol over all queries: means in percent, per-query values (NaN: no positives)."""

    mean_ap: float
    mean_precision: dict[int, float]
    average_precisions: np.ndarray
    precisions: np.ndarray  # (queries, len(kappas))
    kappas: tuple[int, ...] = field(default=KAPPAS)

    def to_json(self) -> dict[str, Any]:
        return {
            "mAP": _percent(self.mean_ap),
            **{f"mP@{k}": _percent(value) for k, value in self.mean_precision.items()},
            "num_queries_evaluated": int(np.isfinite(self.average_precisions).sum()),
            "per_query_ap": [_percent(value) for value in self.average_precisions],
        }


def average_precision(positions: np.ndarray, num_positives: int) -> float:
    """Trapezoidal AP of positives found at 0-based ``positions`` (sorted, junk removed)."""
    found = np.arange(len(positions), dtype=np.float64)
    positions = np.asarray(positions, np.float64)
    before = np.divide(found, positions, out=np.ones_like(found), where=positions > 0)
    after = (found + 1.0) / (positions + 1.0)
    return float(((before + after) / 2.0).sum() / num_positives)


def query_scores(ranking: np.ndarray, positives: np.ndarray, junk: np.ndarray,
                 kappas: tuple[int, ...] = KAPPAS) -> tuple[float, np.ndarray]:
    """AP and P@k of one ranked list of database indices; NaN without positives."""
    if len(positives) == 0:
        return math.nan, np.full(len(kappas), np.nan)
    ranks = np.arange(len(ranking))
    found = ranks[np.isin(ranking, positives)]
    ignored = ranks[np.isin(ranking, junk)]
    # Each positive moves up by the ignored images ranked strictly before it.
    found = found - np.searchsorted(ignored, found, side="left")
    if len(found) == 0:
        return 0.0, np.zeros(len(kappas))
    one_based = found + 1
    cutoffs = np.minimum(one_based.max(), np.asarray(kappas))
    precisions = np.array([(one_based <= c).sum() / c for c in cutoffs], np.float64)
    return average_precision(found, len(positives)), precisions


def compute_map(ranks: Rankings, gnd: list[dict[str, np.ndarray]],
                kappas: tuple[int, ...] = KAPPAS) -> ProtocolResult:
    """``ranks`` (ranked database indices: one column per query, or one list per query)
    against per-query ``{"ok": positives, "junk": ignored}``, as revisitop's ``compute_map``."""
    rankings = columns_of(ranks)
    aps = np.full(len(gnd), np.nan)
    precisions = np.full((len(gnd), len(kappas)), np.nan)
    for query, truth in enumerate(gnd):
        aps[query], precisions[query] = query_scores(
            rankings[query], np.asarray(truth["ok"]), np.asarray(truth.get("junk", [])), kappas)
    evaluated = np.isfinite(aps)
    if not evaluated.any():
        return ProtocolResult(math.nan, {k: math.nan for k in kappas}, aps, precisions, kappas)
    means = precisions[evaluated].mean(axis=0)
    return ProtocolResult(float(aps[evaluated].mean()),
                          {k: float(m) for k, m in zip(kappas, means, strict=True)},
                          aps, precisions, kappas)


def protocol_ground_truth(ground_truth: RevisitedGroundTruth, protocol: str
                          ) -> list[dict[str, np.ndarray]]:
    """Per query ``{"ok", "junk"}`` under ``protocol`` (easy, medium or hard)."""
    positive_lists, ignored_lists = PROTOCOLS[protocol]
    return [{"ok": _joined(query, positive_lists), "junk": _joined(query, ignored_lists)}
            for query in ground_truth.gnd]


def columns_of(ranks: Rankings) -> list[np.ndarray]:
    """Per-query ranked lists of a (database, queries) array or of a list of lists."""
    return list(ranks.T) if isinstance(ranks, np.ndarray) else [np.asarray(r) for r in ranks]


def evaluate_revisited(ranks: Rankings, ground_truth: RevisitedGroundTruth,
                       kappas: tuple[int, ...] = KAPPAS) -> dict[str, ProtocolResult]:
    """Easy, Medium and Hard results of ``ranks`` (db × queries, 0-based indices, or one
    ranked list per query)."""
    check_ranks(ranks, ground_truth, "ranks")
    return {protocol: compute_map(ranks, protocol_ground_truth(ground_truth, protocol), kappas)
            for protocol in PROTOCOLS}


def _joined(query: dict[str, np.ndarray], lists: tuple[str, ...]) -> np.ndarray:
    return np.concatenate([np.asarray(query[name], np.int64).reshape(-1) for name in lists])


def _percent(value: float) -> float | None:
    return None if not math.isfinite(value) else round(100.0 * value, 6)


# -- reading the ground truth and the rankings ----------------------------------------------

class _GroundTruthUnpickler(pickle.Unpickler):
    """Unpickles plain containers and numpy arrays only: a pickle can run any code it
    names, and a ground-truth file needs nothing else."""

    ALLOWED: ClassVar[frozenset[tuple[str, str]]] = frozenset(
        (module, name) for module in ("numpy.core.multiarray", "numpy._core.multiarray")
        for name in ("_reconstruct", "scalar")
    ) | {("numpy", "ndarray"), ("numpy", "dtype")}

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self.ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a ground-truth file")


def unpickle_ground_truth(path: Path) -> Any:
    """The object a revisitop ground-truth pickle holds, unpickled by
    :class:`_GroundTruthUnpickler` (so never code); any failure is an ``InputError`` naming
    the file."""
    path = Path(path)
    try:
        with path.open("rb") as stream:
            return _GroundTruthUnpickler(stream, encoding="latin1").load()
    except FileNotFoundError:
        raise InputError(f"ground truth {path} does not exist; give a revisitop gnd_*.pkl "
                         "file (e.g. gnd_roxford5k.pkl)") from None
    except Exception as error:
        raise InputError(f"ground truth {path} cannot be read as a revisitop gnd pickle "
                         f"({type(error).__name__}: {error})") from None


def read_ground_truth(path: Path) -> RevisitedGroundTruth:
    """Read a revisitop ground-truth pickle (``gnd_roxford5k.pkl``, ``gnd_rparis6k.pkl``)."""
    return _checked_ground_truth(unpickle_ground_truth(path), Path(path))


def _checked_ground_truth(raw: Any, path: Path) -> RevisitedGroundTruth:
    where = f"ground truth {path}"
    if not isinstance(raw, dict) or not {"imlist", "qimlist", "gnd"} <= set(raw):
        raise InputError(f"{where}: expected a dict with imlist, qimlist and gnd")
    imlist = [str(name) for name in raw["imlist"]]
    qimlist = [str(name) for name in raw["qimlist"]]
    gnd = list(raw["gnd"])
    if len(gnd) != len(qimlist):
        raise InputError(f"{where}: gnd has {len(gnd)} entries for {len(qimlist)} queries")
    checked = []
    for index, query in enumerate(gnd):
        if not isinstance(query, dict) or not set(GROUND_TRUTH_LISTS) <= set(query):
            raise InputError(f"{where}: gnd[{index}] needs the lists easy, hard and junk")
        lists = {name: np.asarray(query[name], np.int64).reshape(-1)
                 for name in GROUND_TRUTH_LISTS}
        for name, values in lists.items():
            if len(values) and (values.min() < 0 or values.max() >= len(imlist)):
                raise InputError(f"{where}: gnd[{index}]['{name}'] holds indices outside "
                                 f"imlist (0..{len(imlist) - 1})")
        checked.append({**lists, "bbx": np.asarray(query.get("bbx", []), np.float64)})
    name = path.stem.removeprefix("gnd_")
    return RevisitedGroundTruth(imlist, qimlist, checked, name)


def check_ranks(ranks: Rankings, ground_truth: RevisitedGroundTruth, where: str) -> None:
    """One ranked list per query, each of distinct database indices (it may be shorter than
    the database: images left out are ranked after every listed one)."""
    size, queries = len(ground_truth.imlist), len(ground_truth.qimlist)
    if isinstance(ranks, np.ndarray) and (ranks.ndim != 2 or ranks.shape[1] != queries
                                          or ranks.dtype.kind not in "iu"):
        raise InputError(f"{where}: expected integer ranks of shape (database, {queries} "
                         f"queries), as revisitop's argsort(-sim, axis=0), got "
                         f"{ranks.dtype} {ranks.shape}")
    columns = columns_of(ranks)
    if len(columns) != queries:
        raise InputError(f"{where}: {len(columns)} rankings for {queries} queries")
    for query, column in zip(ground_truth.qimlist, columns, strict=True):
        if len(column) and (column.min() < 0 or column.max() >= size):
            raise InputError(f"{where}: the ranking of query {query} holds indices outside "
                             f"the database (0..{size - 1})")
        if len(np.unique(column)) != len(column):
            raise InputError(f"{where}: the ranking of query {query} lists a database image "
                             "twice")


def read_ranks(path: Path, ground_truth: RevisitedGroundTruth) -> Rankings:
    """(database, queries) ranks from a ``.npy`` array or a text file of ranked pairs."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"ranks {path} does not exist; give a .npy array (database x "
                         "queries) or a text file of `query, database_image[, score]` lines")
    if path.suffix == ".npy":
        try:
            ranks = np.load(path, allow_pickle=False)
        except Exception as error:
            raise InputError(f"ranks {path} cannot be read as a .npy array ({error})") from None
    else:
        ranks = _ranks_from_pairs(path, ground_truth)
    check_ranks(ranks, ground_truth, f"ranks {path}")
    return ranks


def _ranks_from_pairs(path: Path, ground_truth: RevisitedGroundTruth) -> list[np.ndarray]:
    """Ranked lists from ``query, database_image[, score]`` lines (kapture pairs files;
    ``#`` comments): by descending score when every line has one, else in file order."""
    rows = _pair_rows(path)
    database = _name_lookup(ground_truth.imlist)
    queries = _name_lookup(ground_truth.qimlist)
    ranked: dict[int, list[tuple[float, int, int]]] = {}
    scored = all(len(row) >= 3 for _, row in rows)
    for line, row in rows:
        query, image = (_index_of(row[i], lookup, path, line, what)
                        for i, lookup, what in ((0, queries, "query"), (1, database, "image")))
        score = _score(row[2], path, line) if scored else 0.0
        ranked.setdefault(query, []).append((-score, line, image))
    missing = [ground_truth.qimlist[q] for q in range(len(ground_truth.qimlist))
               if q not in ranked]
    if missing:
        raise InputError(f"ranks {path}: no ranked images for {len(missing)} queries (e.g. "
                         f"{missing[0]}); every query of the ground truth needs a ranking")
    return [np.array([image for *_, image in sorted(ranked[q])], np.int64)
            for q in range(len(ground_truth.qimlist))]


def _pair_rows(path: Path) -> list[tuple[int, list[str]]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"ranks {path} cannot be read as text ({error})") from None
    rows = []
    for line, row in enumerate(csv.reader(io.StringIO(text), skipinitialspace=True), 1):
        if not row or row[0].lstrip().startswith("#"):
            continue
        if len(row) < 2:
            raise InputError(f"ranks {path}:{line}: expected `query, database_image[, score]`")
        rows.append((line, [cell.strip() for cell in row]))
    if not rows:
        raise InputError(f"ranks {path} holds no `query, database_image` lines")
    return rows


def _name_lookup(names: list[str]) -> dict[str, int]:
    """Names as given and without directory and extension (kapture names images by path)."""
    lookup = {Path(name).stem: index for index, name in enumerate(names)}
    lookup.update({name: index for index, name in enumerate(names)})
    return lookup


def _index_of(name: str, lookup: dict[str, int], path: Path, line: int, what: str) -> int:
    index = lookup.get(name, lookup.get(Path(name).stem))
    if index is None:
        raise InputError(f"ranks {path}:{line}: {what} {name!r} is not in the ground truth")
    return index


def _score(text: str, path: Path, line: int) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"ranks {path}:{line}: score {text!r} is not a number") from None
