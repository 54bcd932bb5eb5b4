"""rlocs_core.retrieval.search against numpy: exact top-k identical (ties by index), IVF recall."""

import faiss
import numpy as np
import pytest

from rlocs_core.config.settings import SearchSettings
from rlocs_core.errors import InputError, RecipeError
from rlocs_core.localization.candidates import Retriever
from rlocs_core.maps.scene_map import MapImage, SceneMap
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.retrieval.pairs import retrieval_pairs, top_k
from rlocs_core.retrieval.search import SearchIndex, default_nlist

from .conftest import DEFAULT_RECIPE


@pytest.fixture(autouse=True)
def one_faiss_thread():
    """OpenMP threads spin on a busy shared machine (6x slower here); results do not depend
    on the thread count."""
    threads = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(1)
    yield
    faiss.omp_set_num_threads(threads)


def unit(rows: np.ndarray) -> np.ndarray:
    rows = rows.astype(np.float32)
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def numpy_top_k(queries: np.ndarray, database: np.ndarray, k: int) -> np.ndarray:
    """The reference: stable argsort of the negated scores (descending, ties by index)."""
    return np.argsort(-(queries @ database.T), axis=1, kind="stable")[:, :k]


@pytest.mark.parametrize("size, dim, k", [(1, 8, 5), (50, 16, 7), (3000, 64, 20)])
def test_exact_top_k_is_numpys(size, dim, k):
    rng = np.random.default_rng(size)
    database, queries = unit(rng.normal(size=(size, dim))), unit(rng.normal(size=(40, dim)))
    scores, indices = SearchIndex(database, SearchSettings(index="exact")).search(queries, k)
    expected = numpy_top_k(queries, database, k)
    np.testing.assert_array_equal(indices, expected)
    np.testing.assert_allclose(scores, np.take_along_axis(queries @ database.T, expected, 1),
                               atol=1e-5)


def test_ties_are_broken_by_index_even_across_the_kth_place():
    # Integer vectors: exact scores, many equal. 30 copies of one vector tie for the top.
    rng = np.random.default_rng(0)
    database = rng.integers(-2, 3, size=(400, 6)).astype(np.float32)
    database[rng.choice(400, 30, replace=False)] = [1, 1, 1, 0, 0, 0]
    queries = np.vstack([[1, 1, 1, 0, 0, 0], rng.integers(-2, 3, size=(20, 6))]).astype(
        np.float32)
    for k in (1, 5, 12, 40):
        _, indices = SearchIndex(database, SearchSettings(index="exact")).search(queries, k)
        np.testing.assert_array_equal(indices, numpy_top_k(queries, database, k))


def test_ivf_recall_on_noisy_copies_of_database_vectors():
    rng = np.random.default_rng(1)
    database = unit(rng.normal(size=(20_000, 32)))
    sources = rng.choice(20_000, 200, replace=False)
    queries = unit(database[sources] + rng.normal(0, 0.08, size=(200, 32)))
    exact = numpy_top_k(queries, database, 10)
    assert np.array_equal(exact[:, 0], sources)  # the copy's source is the true first

    def overlap(found: np.ndarray) -> float:  # the share of the exact 10-NN found
        return float(np.mean([len(set(f) & set(e)) / 10 for f, e in zip(found, exact,
                                                                            strict=True)]))

    recalls = []
    for nprobe in (8, 32):
        index = SearchIndex(database, SearchSettings(index="ivf", nprobe=nprobe))
        assert index.ivf and index.index.nlist == default_nlist(20_000) == 141  # sqrt(N)
        scores, found = index.search(queries, 10)
        assert np.all(np.diff(scores, axis=1) <= 0)  # ordered like the exact search
        recalls.append(((found[:, 0] == exact[:, 0]).mean(), overlap(found)))
    assert recalls[0][0] >= 0.93 and recalls[1][0] >= 0.99  # measured 0.955, 1.0
    assert recalls[0][1] >= 0.5 and recalls[1][1] >= 0.8  # measured 0.57, 0.87
    again = SearchIndex(database, SearchSettings(index="ivf", nprobe=32)).search(queries, 10)
    np.testing.assert_array_equal(again[1], found)  # seeded training: reproducible


def test_auto_switches_to_ivf_at_the_threshold():
    database = unit(np.random.default_rng(2).normal(size=(200, 8)))
    assert not SearchIndex(database, SearchSettings(ivf_min_size=201)).ivf
    assert SearchIndex(database, SearchSettings(ivf_min_size=200)).ivf


def test_retrieval_pairs_and_top_k_match_the_numpy_definitions():
    rng = np.random.default_rng(3)
    descriptors = unit(rng.normal(size=(30, 12)))
    similarity = descriptors @ descriptors.T
    np.fill_diagonal(similarity, -np.inf)
    neighbours = np.argsort(-similarity, axis=1, kind="stable")[:, :4]
    expected = sorted({(min(i, int(j)), max(i, int(j)))
                       for i, row in enumerate(neighbours) for j in row})
    assert retrieval_pairs(descriptors, 4) == expected
    assert retrieval_pairs(descriptors[:1], 4) == []
    np.testing.assert_array_equal(top_k(descriptors[:3], descriptors, 5),
                                  numpy_top_k(descriptors[:3], descriptors, 5))


def test_query_retrieval_builds_the_maps_index_once():
    rng = np.random.default_rng(4)
    descriptors = unit(rng.normal(size=(25, 16)))
    images = [MapImage(f"img{i}", f"k{i}", None, None) for i in range(25)]
    scene_map = SceneMap(images=images, features={}, global_descriptors=descriptors,
                         points3d=np.zeros((0, 3)), colors=np.zeros((0, 3), np.uint8),
                         point_ids={}, point_attributes={}, global_state={}, manifest={})
    retriever = Retriever(scene_map, SearchSettings())
    query = descriptors[7] + 0.01
    candidates = retriever.retrieve(query, 3)
    assert candidates[0].name == "img7" and [c.rank for c in candidates] == [0, 1, 2]
    expected = numpy_top_k(query[None], descriptors, 3)[0]
    assert [c.name for c in candidates] == [f"img{i}" for i in expected]
    assert [c.similarity for c in candidates] == pytest.approx(descriptors[expected] @ query)
    index = retriever.index
    retriever.retrieve(query, 3)
    assert retriever.index is index and not index.ivf and len(index) == 25
    ivf = Retriever(scene_map, SearchSettings(index="ivf"))
    assert ivf.index.ivf and ivf.index is not index
    assert ivf.retrieve(query, 3)[0].name == "img7"


def test_bad_input_is_named():
    with pytest.raises(InputError, match="database holds no vectors"):
        SearchIndex(np.zeros((0, 4), np.float32))
    index = SearchIndex(np.eye(4, dtype=np.float32))
    with pytest.raises(InputError, match="queries have dimension 3, the database 4"):
        index.search(np.ones((1, 3), np.float32), 2)
    with pytest.raises(InputError, match="NaN or infinite"):
        index.search(np.full((1, 4), np.nan, np.float32), 2)
    with pytest.raises(InputError, match=r"retrieval\.nlist: 10 inverted lists need"):
        SearchIndex(np.eye(4, dtype=np.float32), SearchSettings(index="ivf", nlist=10))
    with pytest.raises(RecipeError, match=r"retrieval\.index: Input should be 'auto', 'exact'"):
        load_recipe(DEFAULT_RECIPE, ["retrieval.index=hnsw"])
