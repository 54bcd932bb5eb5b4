"""Local feature extraction over many images, through the cache and the executor."""

from __future__ import annotations

from rlocs_core.execution.executor import Executor
from rlocs_core.execution.tasks import Task
from rlocs_core.features import Features
from rlocs_core.interfaces import LocalFeature
from rlocs_core.io.sessions import SessionImage, read_session_image
from rlocs_core.maps.feature_cache import FeatureCache


class FeatureExtraction(Task[list[SessionImage], list[Features]]):
    """Features of a batch of images, from the cache where it has them; the rest go to the
    extractor in one ``extract_batch`` call (a Ray worker rebuilds the extractor from its
    class and params, once)."""

    def __init__(self, extractor: LocalFeature, cache: FeatureCache) -> None:
        self.extractor = extractor
        self.cache = cache

    def run(self, batch: list[SessionImage]) -> list[Features]:
        found: list[Features | None] = [self.cache.load(image.path) for image in batch]
        missing = [i for i, features in enumerate(found) if features is None]
        pixels = [read_session_image(batch[i]) for i in missing]
        for i, features in zip(missing, self.extractor.extract_batch(pixels), strict=True):
            self.cache.store(batch[i].path, features)
            found[i] = features
        # The cache keeps no image size, and a plugin may leave it out: the camera has it.
        return [features.with_image_size(image.camera.width, image.camera.height)
                for image, features in zip(batch, found, strict=True)]


def extract_features(
    images: list[SessionImage], extractor: LocalFeature, cache: FeatureCache,
    executor: Executor, description: str = "local features", batch_size: int = 1,
) -> dict[str, Features]:
    """Features of every image by name, from the cache where it has them, extracted
    ``batch_size`` images at a time."""
    batches = [images[i:i + batch_size] for i in range(0, len(images), batch_size)]
    results = executor.map(FeatureExtraction(extractor, cache), batches, description)
    features = [item for batch in results for item in batch]
    return dict(zip((i.name for i in images), features, strict=True))
