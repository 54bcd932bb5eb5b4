"""DenseVLAD-style global descriptor (Torii et al., CVPR 2015), weight-free and offline.

RootSIFT is computed on a dense grid at several patch sizes over a downscaled image,
aggregated by VLAD against a k-means codebook fitted on the mapping images, then
intra-normalised, power-normalised and L2-normalised. The codebook is saved with the map.
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from sklearn.cluster import MiniBatchKMeans

from rlocs_core.errors import InputError
from rlocs_core.interfaces import GlobalDescriptor
from rlocs_plugins.image_ops import l2_normalise, root_sift, to_grey

# OpenCV's SIFT descriptor spans 4 cells of 1.5 * KeyPoint.size pixels each (octave 0).
SIFT_DESCRIPTOR_WIDTH_PER_SIZE = 6.0


class DenseVladParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    clusters: int = Field(64, ge=2, description="codebook size K; the descriptor has K*128 dims")
    image_max_side: int = Field(640, ge=64, description="images are downscaled to this first")
    grid_step_px: int = Field(8, ge=1, description="spacing of the dense grid")
    patch_sizes_px: list[float] = Field(
        default_factory=lambda: [16.0, 24.0, 32.0], min_length=1,
        description="widths of the 4x4-cell SIFT descriptor sampled at every grid point",
    )
    power: float = Field(0.5, gt=0.0, le=1.0, description="signed power normalisation exponent")
    max_fit_descriptors: int = Field(200_000, ge=1000, description="sample size for k-means")
    seed: int = 0


class DenseVLAD(GlobalDescriptor):
    """VLAD over dense RootSIFT with a codebook fitted on the mapping images."""

    name = "densevlad"
    Params = DenseVladParams
    requires_fit = True

    def __init__(self, params: DenseVladParams | None = None) -> None:
        super().__init__(params)
        self._sift = cv2.SIFT_create()
        self._centroids: np.ndarray | None = None

    def dense_descriptors(self, image: np.ndarray) -> np.ndarray:
        """(N, 128) RootSIFT descriptors on the dense grid."""
        grey = to_grey(image)
        scale = self.params.image_max_side / max(grey.shape)
        if scale < 1.0:
            grey = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        step = self.params.grid_step_px
        margin = max(self.params.patch_sizes_px) / 2
        ys = np.arange(margin, grey.shape[0] - margin, step)
        xs = np.arange(margin, grey.shape[1] - margin, step)
        keypoints = [
            cv2.KeyPoint(float(x), float(y), width / SIFT_DESCRIPTOR_WIDTH_PER_SIZE)
            for width in self.params.patch_sizes_px for y in ys for x in xs
        ]
        _, descriptors = self._sift.compute(grey, keypoints)
        if descriptors is None:
            return np.zeros((0, 128), np.float32)
        return root_sift(descriptors)

    def fit(self, images: Iterable[np.ndarray]) -> None:
        rng = np.random.default_rng(self.params.seed)
        per_image = [self.dense_descriptors(image) for image in images]
        descriptors = np.concatenate(per_image) if per_image else np.zeros((0, 128), np.float32)
        if len(descriptors) < self.params.clusters:
            raise InputError(
                f"densevlad: {len(descriptors)} dense descriptors from the mapping images are "
                f"too few for {self.params.clusters} clusters; lower global_descriptor.params."
                "clusters or add mapping images"
            )
        if len(descriptors) > self.params.max_fit_descriptors:
            keep = rng.choice(len(descriptors), self.params.max_fit_descriptors, replace=False)
            descriptors = descriptors[np.sort(keep)]
        kmeans = MiniBatchKMeans(
            n_clusters=self.params.clusters, random_state=self.params.seed, n_init=3,
            batch_size=4096,
        ).fit(descriptors)
        self._centroids = kmeans.cluster_centers_.astype(np.float32)

    def state(self) -> dict[str, np.ndarray]:
        return {} if self._centroids is None else {"centroids": self._centroids}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        centroids = state.get("centroids")
        if centroids is None or centroids.shape != (self.params.clusters, 128):
            raise InputError(
                f"densevlad: the map's codebook does not fit params.clusters="
                f"{self.params.clusters}; rebuild the map with this recipe"
            )
        self._centroids = centroids.astype(np.float32)

    def describe(self, image: np.ndarray) -> np.ndarray:
        if self._centroids is None:
            raise RuntimeError("densevlad: describe() needs a codebook: call fit() or load_state()")
        descriptors = self.dense_descriptors(image)
        k = len(self._centroids)
        vlad = np.zeros((k, 128), np.float32)
        if len(descriptors):
            similarity = descriptors @ self._centroids.T
            distances = (self._centroids**2).sum(1)[None] - 2.0 * similarity
            assignment = distances.argmin(axis=1)
            one_hot = np.zeros((len(descriptors), k), np.float32)
            one_hot[np.arange(len(descriptors)), assignment] = 1.0
            counts = one_hot.sum(axis=0)
            vlad = one_hot.T @ descriptors - counts[:, None] * self._centroids
        vlad = l2_normalise(vlad)  # intra-normalisation against bursty clusters
        vlad = np.sign(vlad) * np.abs(vlad) ** self.params.power
        return l2_normalise(vlad.reshape(-1))
