"""Mapping extraction in batches (``mapping.extraction_batch``): the same features as one
image at a time, cached images left out of the batch the extractor sees."""

from __future__ import annotations

import numpy as np

from rlocs_core.execution.executor import Executor
from rlocs_core.io.sessions import read_session
from rlocs_core.mapping.extraction import extract_features
from rlocs_core.maps.feature_cache import FeatureCache
from rlocs_plugins.sift import OpenCVSift


class BatchRecordingSift(OpenCVSift):
    """SIFT that notes the size of every batch it is given."""

    def __init__(self) -> None:
        super().__init__(OpenCVSift.Params(max_keypoints=300))
        self.batches: list[int] = []

    def extract_batch(self, images):
        self.batches.append(len(images))
        return super().extract_batch(images)


def test_batches_give_the_features_of_one_by_one(small_scene, tmp_path):
    images = read_session(small_scene / "mapping", require_poses=False).images[:5]
    executor = Executor(1, show_progress=False)
    alone = extract_features(images, BatchRecordingSift(), FeatureCache(None, {}), executor)
    sift = BatchRecordingSift()
    cache = FeatureCache(tmp_path, {"plugin": "sift"})
    batched = extract_features(images, sift, cache, executor, batch_size=2)
    assert sift.batches == [2, 2, 1] and list(batched) == [i.name for i in images]
    for name, features in alone.items():
        np.testing.assert_array_equal(batched[name].keypoints, features.keypoints)
        np.testing.assert_array_equal(batched[name].descriptors, features.descriptors)
        assert batched[name].image_size == features.image_size
    cache.directory.joinpath(next(iter(cache.directory.iterdir())).name).unlink()
    again = BatchRecordingSift()
    extract_features(images, again, cache, executor, batch_size=5)
    assert again.batches == [1]  # only the image whose cache entry was removed
