"""The threads backend gives every thread its own plugin instances: plugins
need not be thread-safe, and one shared instance gave wrong features under 2 workers."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rlocs_core.execution.executor import Executor
from rlocs_core.execution.tasks import PerThread, Task
from rlocs_core.interfaces import Plugin
from rlocs_core.localization import Localizer
from rlocs_core.localization.session import QueryLocalization, localize_session
from rlocs_core.mapping import build_map
from rlocs_core.maps.storage import load_map
from rlocs_core.registry.recipes import load_recipe
from tests.conftest import DEFAULT_RECIPE, LEARNED_CPU, REPO, SHARED

ITEMS = 48


class Scratch(Plugin):
    """A plugin that keeps per-call state in the object, as OpenCV's CLAHE kept its scratch
    buffers: correct on one thread, wrong when two threads interleave."""

    kind = "test"
    name = "scratch"

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.buffer = 0
        self.users: set[int] = set()

    def double(self, value: int) -> int:
        self.users.add(threading.get_ident())
        self.buffer = value
        time.sleep(0.002)  # another thread may overwrite the buffer now
        return 2 * self.buffer


class Doubling(Task[int, tuple[int, Scratch]]):
    def __init__(self, plugin: Scratch) -> None:
        self.plugin = plugin

    def run(self, item: int) -> tuple[int, Scratch]:
        return self.plugin.double(item), self.plugin


def test_each_thread_runs_a_task_with_its_own_plugin_instance():
    results = list(Executor(4, False, "threads").map(Doubling(Scratch()), range(ITEMS), "x"))
    assert [value for value, _ in results] == [2 * i for i in range(ITEMS)]
    instances = {id(plugin): plugin for _, plugin in results}.values()
    assert len(instances) > 1  # the pool did run on several threads
    assert all(len(plugin.users) == 1 for plugin in instances)


def test_a_plain_function_gets_each_threads_own_plugin_through_per_thread():
    plugins = PerThread(Scratch())
    results = list(Executor(4, False, "threads").map(
        lambda item: (plugins.get().double(item), plugins.get()), range(ITEMS), "x"))
    assert [value for value, _ in results] == [2 * i for i in range(ITEMS)]
    assert all(len(plugin.users) == 1 for plugin in {id(p): p for _, p in results}.values())
    assert plugins.get() is plugins._plugin  # the thread that made it keeps the original


def _plugins(localizer: Localizer) -> list[Plugin]:
    """Every plugin a localizer calls, its escalation's and learned localizer's included."""
    components = localizer.components
    found = [components.local_feature, components.matcher, components.global_descriptor,
             components.pose_solver, *components.observation_filters,
             localizer.candidate_matcher.matcher, localizer.escalation.conditioned,
             localizer.escalation.components.local_feature,
             localizer.escalation.components.pose_solver]
    if localizer.learned is not None:
        found += _plugins(localizer.learned)
    return [plugin for plugin in found if plugin is not None]


def test_a_query_task_replica_shares_the_map_but_no_plugin(learned_small_map, monkeypatch):
    monkeypatch.setenv("RLOCS_WEIGHTS", str(SHARED / "weights"))
    recipe = load_recipe(DEFAULT_RECIPE, LEARNED_CPU)
    localizer = Localizer(load_map(learned_small_map), recipe)
    assert localizer.learned is not None and localizer.escalation.conditioned is not None
    task = QueryLocalization(recipe, learned_small_map, localizer.registry, localizer)
    replica = task.replica().localizer
    assert replica.map is localizer.map and replica.retriever is localizer.retriever
    assert replica.learned.map is localizer.learned.map
    original = {id(plugin) for plugin in _plugins(localizer)}
    assert not original & {id(plugin) for plugin in _plugins(replica)}
    assert len(_plugins(replica)) == len(_plugins(localizer))
    # The replica's global descriptor got the map's fitted state (DenseVLAD's codebook).
    pixels = np.random.default_rng(0).integers(0, 255, (240, 320, 3), np.uint8)
    np.testing.assert_array_equal(replica.components.global_descriptor.describe(pixels),
                                  localizer.components.global_descriptor.describe(pixels))


def _sift_night_map(scene: Path, out: Path, workers: int):
    recipe = load_recipe(REPO / "recipes" / "sift-night.yaml", [
        f"execution.workers={workers}", "localization.escalation.learned.enabled=false"])
    scene_map, _ = build_map(recipe, scene / "mapping", out, out.parent / "cache",
                             show_progress=False)
    return scene_map


# One library thread each: DenseVLAD's k-means spinning OpenMP threads on a busy 2-core
# machine took most of the time; the 4 workers still call the plugins at once.
@pytest.mark.usefixtures("single_threaded")
def test_sift_night_mapping_is_bit_identical_with_1_and_4_workers(small_scene, tmp_path):
    one = _sift_night_map(small_scene, tmp_path / "one" / "map", 1)
    four = _sift_night_map(small_scene, tmp_path / "four" / "map", 4)
    for image in one.images:
        a, b = one.features[image.name], four.features[image.name]
        np.testing.assert_array_equal(a.keypoints, b.keypoints)
        np.testing.assert_array_equal(a.descriptors, b.descriptors)
        np.testing.assert_array_equal(one.point_ids[image.name], four.point_ids[image.name])
    np.testing.assert_array_equal(one.global_descriptors, four.global_descriptors)
    np.testing.assert_array_equal(one.points3d, four.points3d)
    assert len(one.points3d) > 100
    written = load_map(tmp_path / "four" / "map")
    for image in one.images:
        np.testing.assert_array_equal(written.features[image.name].descriptors,
                                      one.features[image.name].descriptors)


@pytest.mark.usefixtures("single_threaded")
def test_threads_backend_localizes_a_session_as_one_worker_does(small_map, small_scene, tmp_path):
    runs = []
    for count in (1, 4):
        recipe = load_recipe(DEFAULT_RECIPE, [f"execution.workers={count}"])
        runs.append(localize_session(recipe, small_map, small_scene / "query_night",
                                     tmp_path / f"out{count}", show_progress=False))
    for first, second in zip(*(run.results for run in runs), strict=True):
        assert (first.cam_from_world is None) == (second.cam_from_world is None)
        if first.cam_from_world is not None:
            np.testing.assert_array_equal(first.cam_from_world.rotation,
                                          second.cam_from_world.rotation)
            np.testing.assert_array_equal(first.cam_from_world.translation,
                                          second.cam_from_world.translation)


def test_items_running_when_another_fails_are_reported_before_the_error():
    """A journal keeps every query finished before a run fails, on any number of threads."""
    started = threading.Barrier(2)

    def work(item: int) -> int:
        if item > 1:  # taken up only once item 0 or 1 is done: no partner at the barrier
            return item * 10
        started.wait(timeout=10)
        if item == 0:
            raise ValueError("item 0 failed")
        time.sleep(0.2)  # still running when item 0 fails
        return item * 10

    reported = []
    with pytest.raises(ValueError, match="item 0 failed"):
        for index, result in Executor(2, show_progress=False).map_unordered(work, [0, 1, 2, 3],
                                                                            "items"):
            reported.append((index, result))
    # Item 1 was running: reported. Items 2 and 3 are cancelled, unless a thread took one up
    # in the moment between item 0's failure and the cancelling: then it is reported too.
    assert (1, 10) in reported
    assert all(result == index * 10 and index != 0 for index, result in reported)


def test_of_items_failing_together_the_first_in_order_is_raised():
    """The message names the same file whichever thread failed first."""
    both_started = threading.Barrier(2)

    def work(item: int) -> int:
        both_started.wait(timeout=10)
        if item == 1:
            raise ValueError("item 1 failed")
        time.sleep(0.2)  # item 1 fails first
        raise ValueError("item 0 failed")

    with pytest.raises(ValueError, match="item 0 failed"):
        list(Executor(2, show_progress=False).map_unordered(work, [0, 1], "items"))
