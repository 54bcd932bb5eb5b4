"""The Ray backend (a local cluster, 2 workers) gives bit-identical maps and localization
results to the serial backend; tasks travel as plugin blueprints, not as built plugins.

The one difference: Ray runs each worker with one thread, and DenseVLAD's descriptors depend
on the number of BLAS threads in their last bits, so the retrieval similarities of
queries.json do too (poses do not, here). With one thread in this process as well (the test
suite's setting), every file is identical."""

from __future__ import annotations

import json
import os
import pickle
import sys
from typing import Any

import numpy as np
import pytest

from rlocs_core.errors import InputError, RecipeError
from rlocs_core.execution.executor import Executor
from rlocs_core.execution.tasks import PluginBlueprint, Task
from rlocs_core.localization.session import (
    LTVL_RESULTS,
    QUERY_RECORDS,
    TRAJECTORIES,
    QueryLocalization,
    localize_session,
)
from rlocs_core.mapping import build_map
from rlocs_core.mapping.extraction import FeatureExtraction
from rlocs_core.maps.feature_cache import FeatureCache
from rlocs_core.registry.discovery import default_registry
from rlocs_core.registry.recipes import load_recipe

from .conftest import DEFAULT_RECIPE, library_threads
from .test_resume import assert_same_map, assert_same_results, without_timings

RAY = ["execution.backend=ray", "execution.workers=2"]


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray cluster for this module; token authentication off, so that Ray does not
    write ~/.ray/auth_token for a cluster that lives a few seconds."""
    ray = pytest.importorskip("ray", reason="the Ray extra is not installed (rlocs[ray])")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAY_AUTH_MODE", "disabled")
        yield ray
        ray.shutdown()


def test_a_task_pickles_its_plugins_as_blueprints(tmp_path):
    sift = default_registry().create("local_feature", "sift", {"max_keypoints": 100})
    task = FeatureExtraction(sift, FeatureCache(tmp_path, {"plugin": "sift"}))
    state = task.__getstate__()
    assert state["extractor"] == PluginBlueprint(type(sift), sift.params)
    copy = pickle.loads(pickle.dumps(task))
    assert type(copy.extractor) is type(sift) and copy.extractor is not sift
    assert copy.extractor.params == sift.params and copy.cache.directory == task.cache.directory


def test_a_pickled_query_task_leaves_out_its_prepared_localizer(small_map):
    recipe = load_recipe(DEFAULT_RECIPE)
    task = QueryLocalization(recipe, small_map, default_registry())
    task.prepare()
    assert task.localizer is not None
    state = task.__getstate__()
    assert "localizer" not in state and state["map_dir"] == small_map
    copy = pickle.loads(pickle.dumps(task))
    # Explicitly None, so the worker's prepare builds it: no attribute missing.
    assert copy.localizer is None and copy.map_dir == small_map
    copy.prepare()
    assert copy.localizer is not task.localizer and copy.localizer.map is not task.localizer.map


def test_without_ray_the_backend_says_how_to_install_it(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    sift = default_registry().create("local_feature", "sift", {})
    task = FeatureExtraction(sift, FeatureCache(None, {"plugin": "sift"}))
    with pytest.raises(RecipeError, match=r"pip install 'rlocs\[ray\]'"):
        list(Executor(2, False, "ray").map(task, [object()], "x"))


@pytest.mark.parametrize("change", [["execution.backend=serial", "execution.workers=2"],
                                    ["execution.address=auto"]])
def test_execution_settings_that_do_not_fit_their_backend_are_refused(change):
    with pytest.raises(RecipeError, match="execution"):
        load_recipe(DEFAULT_RECIPE, change)


def without_similarities(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{**record, "candidates": [{k: v for k, v in candidate.items() if k != "similarity"}
                                      for candidate in record["candidates"]]}
            for record in records]


@pytest.mark.slow
def test_ray_gives_the_serial_map_and_results_bit_for_bit(local_ray, small_scene, small_map,
                                                           tmp_path):
    recipe = load_recipe(DEFAULT_RECIPE, RAY)
    build_map(recipe, small_scene / "mapping", tmp_path / "map", None, show_progress=False)
    assert_same_map(tmp_path / "map", small_map, same_recipe=False)

    serial, queries = load_recipe(DEFAULT_RECIPE), small_scene / "query_day"
    run = localize_session(recipe, small_map, queries, tmp_path / "ray", show_progress=False)
    assert run.num_resumed == 0 and len(run.results) > 1
    with library_threads(1):
        localize_session(serial, small_map, queries, tmp_path / "serial-1", show_progress=False)
    assert_same_results(tmp_path / "ray", tmp_path / "serial-1", same_recipe=False)

    # With one thread per core, DenseVLAD's query descriptors differ in the last bits (a
    # BLAS reduction split another way), and so do the retrieval similarities; nothing else.
    with library_threads(os.cpu_count() or 1):
        localize_session(serial, small_map, queries, tmp_path / "serial", show_progress=False)
    for name in (TRAJECTORIES, LTVL_RESULTS):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes()
    records = [json.loads((tmp_path / d / QUERY_RECORDS).read_text()) for d in ("ray", "serial")]
    assert ([without_timings(r) for r in without_similarities(records[0])]
            == [without_timings(r) for r in without_similarities(records[1])])
    similarities = [[c["similarity"] for r in rs for c in r["candidates"]] for rs in records]
    np.testing.assert_allclose(similarities[0], similarities[1], rtol=1e-6)


class _Refusing(Task):
    """Fails on the item it is told to, as a plugin refusing a bad image does."""

    def __init__(self, bad: int) -> None:
        self.bad = bad

    def run(self, item: int) -> int:
        if item == self.bad:
            raise InputError(f"item {item} is refused")
        return 2 * item


def test_a_worker_s_error_is_raised_as_itself_and_the_next_run_starts_afresh(local_ray):
    executor = Executor(2, False, "ray")
    with pytest.raises(InputError, match="item 3 is refused"):
        list(executor.map(_Refusing(3), list(range(6)), "items"))
    assert list(executor.map(_Refusing(-1), list(range(6)), "items")) == [0, 2, 4, 6, 8, 10]
