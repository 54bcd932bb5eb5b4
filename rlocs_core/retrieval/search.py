"""Nearest neighbours of global descriptors by inner product, with faiss.

One index serves mapping pairs (``retrieval.retrieval_pairs``) and query retrieval
(``localization.candidates.Retriever``). Exact search is ``IndexFlatIP``; above a size
threshold (recipe ``retrieval:``) an ``IndexIVFFlat`` probes ``nprobe`` of ``nlist`` inverted
lists. Results are ordered exactly as a stable numpy argsort of the scores would order
them: by descending score, ties by ascending database index.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from rlocs_core.config.settings import SearchSettings
from rlocs_core.errors import InputError

if TYPE_CHECKING:  # imported when an index is built: recipes load without faiss
    import faiss

# faiss warns below 39 training points per inverted list; its k-means needs that many.
MIN_POINTS_PER_LIST = 39
# Training vectors per list by default: k-means time grows with them, recall hardly does.
TRAIN_POINTS_PER_LIST = 64


class SearchIndex:
    """An inner-product index over (N, D) database vectors, built once, searched often."""

    def __init__(self, database: np.ndarray, settings: SearchSettings | None = None) -> None:
        import faiss

        settings = settings or SearchSettings()
        database = _as_matrix(database, "database")
        # Only faiss's copy is kept: the caller may free its array.
        self.size, self.dim = database.shape
        if self.size == 0:
            raise InputError("search: the database holds no vectors; nothing can be retrieved")
        self.ivf = settings.uses_ivf(self.size)
        self.index = (_ivf_index(database, settings) if self.ivf
                      else faiss.IndexFlatIP(self.dim))
        self.index.add(database)

    def __len__(self) -> int:
        return self.size

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Scores and indices (Q, min(k, N)) of each query's best database vectors.

        Rows are ordered by descending score, ties by ascending index. An IVF index may find
        fewer than k vectors in the lists it probes; the missing places hold index -1 and
        score -inf.
        """
        queries = _as_matrix(queries, "queries")
        if queries.shape[1] != self.dim:
            raise InputError(f"search: queries have dimension {queries.shape[1]}, the database "
                             f"{self.dim}; describe both with one descriptor")
        k = min(int(k), len(self))
        if k <= 0 or len(queries) == 0:
            return np.zeros((len(queries), 0), np.float32), np.zeros((len(queries), 0), np.int64)
        # A few more than k, so that a tie across the k-th place is seen and broken by index.
        wanted = min(len(self), k + max(8, k // 4))
        scores, indices = self.index.search(queries, wanted)
        scores = np.where(indices < 0, -np.inf, scores).astype(np.float32)
        order = np.lexsort((np.where(indices < 0, np.iinfo(np.int64).max, indices), -scores))
        scores = np.take_along_axis(scores, order, axis=1)
        indices = np.take_along_axis(indices, order, axis=1)
        unresolved = (wanted < len(self)) & np.isfinite(scores[:, k - 1]) & (
            scores[:, k - 1] == scores[:, -1])
        for row in np.flatnonzero(unresolved):  # the tie may reach past what was fetched
            scores[row, :k], indices[row, :k] = self._tied_row(queries[row], k)
        return scores[:, :k], indices[:, :k].astype(np.int64)

    def _tied_row(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """One query's top k by faiss scores over every candidate: the exact tie-break."""
        scores, indices = self.index.search(query[None], len(self))
        keep = indices[0] >= 0
        scores, indices = scores[0][keep], indices[0][keep]
        order = np.lexsort((indices, -scores))[:k]
        found_scores = np.full(k, -np.inf, np.float32)
        found = np.full(k, -1, np.int64)
        found_scores[: len(order)], found[: len(order)] = scores[order], indices[order]
        return found_scores, found


def _as_matrix(vectors: np.ndarray, what: str) -> np.ndarray:
    matrix = np.ascontiguousarray(np.atleast_2d(vectors), dtype=np.float32)
    if matrix.ndim != 2:
        raise InputError(f"search: {what} must be (N, D) vectors, got shape {matrix.shape}")
    if not np.isfinite(matrix).all():
        raise InputError(f"search: {what} hold NaN or infinite values; check the descriptor")
    return matrix


def default_nlist(size: int) -> int:
    """sqrt(N) inverted lists, few enough that each gets 39 training vectors."""
    return max(1, min(round(math.sqrt(size)), size // MIN_POINTS_PER_LIST))


def _ivf_index(database: np.ndarray, settings: SearchSettings) -> faiss.IndexIVFFlat:
    import faiss

    size, dim = database.shape
    nlist = settings.nlist or default_nlist(size)
    if nlist > size:
        raise InputError(f"retrieval.nlist: {nlist} inverted lists need at least as many "
                         f"vectors, but there are {size}; lower nlist or use index: exact")
    index = faiss.IndexIVFFlat(faiss.IndexFlatIP(dim), dim, nlist, faiss.METRIC_INNER_PRODUCT)
    index.cp.seed = settings.seed
    index.nprobe = min(settings.nprobe, nlist)
    limit = settings.train_size or TRAIN_POINTS_PER_LIST * nlist
    training = database
    if size > limit:
        rng = np.random.default_rng(settings.seed)
        training = database[np.sort(rng.choice(size, max(limit, nlist), replace=False))]
    index.train(training)
    return index
