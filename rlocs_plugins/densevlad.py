"""DenseVLAD-style global descriptor (Torii et al., CVPR 2015), weight-free and offline.

RootSIFT is computed on a dense grid at several patch sizes over a downscaled image,
aggregated by VLAD against a k-means codebook fitted on the mapping images, then
intra-normalised, power-normalised and L2-normalised. The codebook is saved with the map.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.errors import InputError
from rlocs_core.execution.substeps import substep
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
    max_fit_descriptors: int = Field(
        200_000, ge=1000, description="k-means runs on a uniform sample of this many dense "
        "descriptors of the mapping images (a streamed reservoir)")
    seed: int = 0


class DenseVLAD(GlobalDescriptor):
    """VLAD over dense RootSIFT with a codebook fitted on the mapping images."""

    name = "densevlad"
    Params = DenseVladParams
    requires_fit = True
    #: dense SIFT held in memory by ``fit_describe`` (about 1.5 MB per image at the default
    #: 640 px); the rest waits in a temporary directory ($TMPDIR) until the codebook exists
    sift_memory_bytes: ClassVar[int] = 1 << 30

    def __init__(self, params: DenseVladParams | None = None) -> None:
        super().__init__(params)
        self._sift = cv2.SIFT_create()
        self._centroids: np.ndarray | None = None

    def dense_sift(self, image: np.ndarray) -> np.ndarray:
        """(N, 128) uint8 SIFT on the dense grid: OpenCV's values are whole numbers 0..255,
        so uint8 holds them exactly in a quarter of the memory."""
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
            return np.zeros((0, 128), np.uint8)
        return np.rint(descriptors).astype(np.uint8)

    def dense_descriptors(self, image: np.ndarray) -> np.ndarray:
        """(N, 128) RootSIFT descriptors on the dense grid."""
        return root_sift(self.dense_sift(image))

    def fit(self, images: Iterable[np.ndarray]) -> None:
        reservoir = DescriptorReservoir(self.params.max_fit_descriptors, self.params.seed)
        for image in images:
            reservoir.add(self.dense_descriptors(image))
        self._fit_codebook(reservoir)

    def fit_describe(self, images: Iterable[tuple[str, np.ndarray]]) -> dict[str, np.ndarray]:
        """Codebook and descriptors from one dense-SIFT pass over the mapping images: each
        image's SIFT is kept (uint8; spilled to a temporary directory beyond
        ``sift_memory_bytes``) until the codebook exists, then aggregated."""
        reservoir = DescriptorReservoir(self.params.max_fit_descriptors, self.params.seed)
        with SiftStore(self.sift_memory_bytes) as store:
            for name, image in images:
                sift = self.dense_sift(image)
                reservoir.add(root_sift(sift))
                store.put(name, sift)
            self._fit_codebook(reservoir)
            return {name: self._vlad(root_sift(sift)) for name, sift in store.items()}

    def _fit_codebook(self, reservoir: DescriptorReservoir) -> None:
        # scikit-learn takes a second to import: only a map build that fits pays for it
        from sklearn.cluster import MiniBatchKMeans

        if reservoir.seen < self.params.clusters:
            raise InputError(
                f"densevlad: {reservoir.seen} dense descriptors from the mapping images are "
                f"too few for {self.params.clusters} clusters; lower global_descriptor.params."
                "clusters or add mapping images"
            )
        kmeans = MiniBatchKMeans(
            n_clusters=self.params.clusters, random_state=self.params.seed, n_init=3,
            batch_size=4096,
        ).fit(reservoir.sample())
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
        with substep("dense-sift"):
            descriptors = self.dense_descriptors(image)
        return self._vlad(descriptors)

    def _vlad(self, descriptors: np.ndarray) -> np.ndarray:
        """VLAD of (N, 128) RootSIFT against the codebook: intra-, power-, L2-normalised."""
        k = len(self._centroids)
        vlad = np.zeros((k, 128), np.float32)
        if len(descriptors):
            with substep("assign"):
                similarity = descriptors @ self._centroids.T
                distances = (self._centroids**2).sum(1)[None] - 2.0 * similarity
                assignment = distances.argmin(axis=1)
            with substep("aggregate"):
                vlad = self._residual_sums(descriptors, assignment)
        vlad = l2_normalise(vlad)  # intra-normalisation against bursty clusters
        vlad = np.sign(vlad) * np.abs(vlad) ** self.params.power
        return l2_normalise(vlad.reshape(-1))

    def _residual_sums(self, descriptors: np.ndarray, assignment: np.ndarray) -> np.ndarray:
        """Per cluster, the sum of its descriptors' residuals to the centroid."""
        from scipy.sparse import csr_matrix

        k = len(self._centroids)
        # A sparse one-hot product adds each row once; a dense (K, N) one-hot through BLAS
        # does K times the work and, on a busy 2-core machine, its threads can take 0.3 s.
        members = csr_matrix((np.ones(len(assignment), np.float32),
                              (assignment, np.arange(len(assignment)))), shape=(k, len(assignment)))
        counts = np.bincount(assignment, minlength=k).astype(np.float32)
        return np.asarray(members @ descriptors, np.float32) - counts[:, None] * self._centroids


class DescriptorReservoir:
    """A uniform random sample of at most ``capacity`` of the rows added, in bounded memory
    (Vitter's algorithm R, seeded). While fewer rows than ``capacity`` came, it holds them
    all, in order."""

    def __init__(self, capacity: int, seed: int) -> None:
        self.capacity = capacity
        self.seen = 0
        self._rng = np.random.default_rng(seed)
        self._chunks: list[np.ndarray] = []
        self._full: np.ndarray | None = None

    def add(self, rows: np.ndarray) -> None:
        if self._full is None:
            take = min(self.capacity - self.seen, len(rows))
            self._chunks.append(rows[:take].copy())
            self.seen += take
            rows = rows[take:]
            if self.seen == self.capacity:
                self._full, self._chunks = np.concatenate(self._chunks), []
        if len(rows) == 0:
            return
        # Row t (0-based over all rows seen) replaces a random slot with probability cap/(t+1).
        slots = self._rng.integers(0, self.seen + np.arange(1, len(rows) + 1))
        chosen = np.flatnonzero(slots < self.capacity)
        # Of several rows drawing one slot the last wins, as in the sequential algorithm.
        _, last = np.unique(slots[chosen][::-1], return_index=True)
        winners = chosen[::-1][last]
        self._full[slots[winners]] = rows[winners]
        self.seen += len(rows)

    def sample(self) -> np.ndarray:
        """The (min(seen, capacity), D) rows held."""
        if self._full is not None:
            return self._full
        return np.concatenate(self._chunks) if self._chunks else np.zeros((0, 128), np.float32)


class SiftStore:
    """Per-image uint8 descriptors kept in memory up to a byte budget and spilled to a
    temporary directory beyond it (removed on exit); ``items()`` in insertion order."""

    def __init__(self, memory_bytes: int) -> None:
        self.memory_bytes = memory_bytes
        self._held = 0
        self._entries: dict[str, np.ndarray | Path] = {}
        self._directory: tempfile.TemporaryDirectory[str] | None = None

    def __enter__(self) -> SiftStore:
        return self

    def __exit__(self, *_: object) -> None:
        if self._directory is not None:
            self._directory.cleanup()

    def put(self, name: str, descriptors: np.ndarray) -> None:
        if self._held + descriptors.nbytes <= self.memory_bytes:
            self._entries[name] = descriptors
            self._held += descriptors.nbytes
            return
        if self._directory is None:
            self._directory = tempfile.TemporaryDirectory(prefix="rlocs-densevlad-")
        path = Path(self._directory.name) / f"{len(self._entries)}.npy"
        np.save(path, descriptors)
        self._entries[name] = path

    def items(self) -> Iterator[tuple[str, np.ndarray]]:
        for name, entry in self._entries.items():
            yield name, (np.load(entry) if isinstance(entry, Path) else entry)
