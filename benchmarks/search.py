"""Global-descriptor search (rlocs_core.retrieval.search): exact IndexFlatIP against IndexIVFFlat.

Random unit database vectors (dimension 512); each query is a noisy copy of one database
vector (cosine about 0.8 with it), as a revisit of a mapped place. Per database size and
index: build seconds, seconds per query (one batch of all queries), Recall@K (the share of
queries whose source vector is among the first K) and the share of the exact 10 nearest
neighbours the index returns (10-NN overlap; 1 for the exact index by definition).

    .venv/bin/python benchmarks/search.py [--sizes 1000 100000 1000000] [--queries 200]
        [--threads 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import faiss
import numpy as np
from bench_common import write_results

from rlocs_core.config.settings import SearchSettings
from rlocs_core.retrieval.search import SearchIndex

RESULTS = Path(__file__).resolve().parent / "results" / "search.json"
KS = (1, 5, 10)


def random_database(size: int, dim: int, seed: int) -> np.ndarray:
    """(size, dim) float32 unit rows, generated in chunks (no float64 copy of the whole)."""
    rng = np.random.default_rng(seed)
    database = np.empty((size, dim), np.float32)
    for start in range(0, size, 100_000):
        chunk = rng.standard_normal((min(100_000, size - start), dim), dtype=np.float32)
        database[start:start + len(chunk)] = chunk / np.linalg.norm(chunk, axis=1,
                                                                    keepdims=True)
    return database


def noisy_queries(database: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed + 1)
    sources = rng.choice(len(database), count, replace=False)
    noise = rng.standard_normal((count, database.shape[1]), dtype=np.float32)
    noise *= 0.75 / np.linalg.norm(noise, axis=1, keepdims=True)
    queries = database[sources] + noise
    return queries / np.linalg.norm(queries, axis=1, keepdims=True), sources


def measure(database: np.ndarray, queries: np.ndarray, sources: np.ndarray,
            settings: SearchSettings, exact_top10: np.ndarray | None
            ) -> tuple[dict, np.ndarray]:
    start = time.perf_counter()
    index = SearchIndex(database, settings)
    built = time.perf_counter() - start
    start = time.perf_counter()
    _, found = index.search(queries, max(KS))
    per_query = (time.perf_counter() - start) / len(queries)
    reference = found if exact_top10 is None else exact_top10
    overlap = np.mean([len(set(f) & set(e)) / 10 for f, e in zip(found, reference, strict=True)])
    result = {
        "index": "ivf" if index.ivf else "exact",
        "nlist": int(index.index.nlist) if index.ivf else None,
        "nprobe": int(index.index.nprobe) if index.ivf else None,
        "build_seconds": built, "seconds_per_query": per_query,
        "recall_at": {k: float((found[:, :k] == sources[:, None]).any(1).mean()) for k in KS},
        "knn10_overlap": float(overlap),
    }
    return result, found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 100_000, 1_000_000])
    parser.add_argument("--dim", type=int, default=512)
    parser.add_argument("--queries", type=int, default=200)
    parser.add_argument("--nprobe", type=int, default=SearchSettings().nprobe)
    parser.add_argument("--threads", type=int, default=1,
                        help="faiss OpenMP threads (1: spinning threads slow a shared machine)")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args()
    faiss.omp_set_num_threads(args.threads)
    rows = []
    print(f"{'database':>10} {'index':>6} {'nlist':>6} {'nprobe':>6} {'build s':>8} "
          f"{'ms/query':>9} " + " ".join(f"{f'R@{k}':>6}" for k in KS) + f" {'10-NN':>6}")
    for size in args.sizes:
        database = random_database(size, args.dim, seed=size)
        queries, sources = noisy_queries(database, args.queries, seed=size)
        exact, top10 = measure(database, queries, sources, SearchSettings(index="exact"), None)
        ivf, _ = measure(database, queries, sources,
                         SearchSettings(index="ivf", nprobe=args.nprobe), top10)
        del database
        for result in (exact, ivf):
            rows.append({"database_size": size, "dim": args.dim, **result})
            print(f"{size:>10} {result['index']:>6} {result['nlist'] or '-':>6} "
                  f"{result['nprobe'] or '-':>6} {result['build_seconds']:>8.2f} "
                  f"{1000 * result['seconds_per_query']:>9.3f} "
                  + " ".join(f"{result['recall_at'][k]:>6.3f}" for k in KS)
                  + f" {result['knn10_overlap']:>6.3f}")
    write_results(args.json, {"queries": args.queries, "query_noise_norm": 0.75,
                              "faiss_threads": args.threads, "rows": rows})


if __name__ == "__main__":
    main()
