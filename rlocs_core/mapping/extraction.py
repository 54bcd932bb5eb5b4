"""Local feature extraction over many images, through the cache and the executor."""

from __future__ import annotations

from rlocs_core.executor import Executor
from rlocs_core.features import Features
from rlocs_core.interfaces import LocalFeature
from rlocs_core.mapping.cache import FeatureCache
from rlocs_core.sessions import SessionImage, read_session_image


def extract_features(
    images: list[SessionImage], extractor: LocalFeature, cache: FeatureCache,
    executor: Executor, description: str = "local features",
) -> dict[str, Features]:
    """Features of every image by name, from the cache where it has them."""
    def one(image: SessionImage) -> Features:
        cached = cache.load(image.path)
        if cached is not None:
            # The cache keeps no image size: the session's camera has it.
            return cached.with_image_size(image.camera.width, image.camera.height)
        pixels = read_session_image(image)
        features = extractor.extract(pixels).with_image_size(pixels.shape[1], pixels.shape[0])
        cache.store(image.path, features)
        return features

    return dict(zip((i.name for i in images), executor.map(one, images, description),
                    strict=True))
