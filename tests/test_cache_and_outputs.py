import os

import numpy as np
import pytest

from rlocs_core.cache import FeatureCache
from rlocs_core.features import Features
from rlocs_core.outputs import atomic_directory


def features(n: int = 5) -> Features:
    rng = np.random.default_rng(n)
    return Features(rng.random((n, 2), np.float32), rng.random(n, np.float32),
                    rng.random((n, 8), np.float32))


def test_cache_round_trip_and_keys(tmp_path):
    image = tmp_path / "a.png"
    image.write_bytes(b"pixels")
    identity = {"plugin": "sift", "params": {"max_keypoints": 10}}
    cache = FeatureCache(tmp_path / "cache", identity)
    assert cache.load(image) is None
    cache.store(image, features())
    loaded = cache.load(image)
    np.testing.assert_array_equal(loaded.descriptors, features().descriptors)
    other_params = FeatureCache(tmp_path / "cache", {**identity, "params": {"max_keypoints": 11}})
    assert other_params.load(image) is None, "other params must not share entries"
    os.utime(image, ns=(1, 1))
    assert cache.load(image) is None, "a modified image must not reuse old features"


def test_damaged_cache_entry_is_recomputed_not_trusted(tmp_path):
    image = tmp_path / "a.png"
    image.write_bytes(b"pixels")
    cache = FeatureCache(tmp_path / "cache", {"plugin": "sift", "params": {}})
    cache.store(image, features())
    (entry,) = cache.directory.glob("*.npz")
    entry.write_bytes(b"not a zip")
    assert cache.load(image) is None


def test_disabled_cache_stores_nothing(tmp_path):
    image = tmp_path / "a.png"
    image.write_bytes(b"pixels")
    cache = FeatureCache(None, {"plugin": "sift", "params": {}})
    cache.store(image, features())
    assert cache.load(image) is None


def test_atomic_directory_replaces_only_on_success(tmp_path):
    final = tmp_path / "out"
    with atomic_directory(final) as staging:
        (staging / "a.txt").write_text("first")
    assert (final / "a.txt").read_text() == "first"
    with pytest.raises(RuntimeError), atomic_directory(final) as staging:
        (staging / "a.txt").write_text("second")
        raise RuntimeError("boom")
    assert (final / "a.txt").read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with atomic_directory(final) as staging:
        (staging / "b.txt").write_text("third")
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]
