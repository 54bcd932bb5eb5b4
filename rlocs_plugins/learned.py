"""The common base of local features computed by torch networks.

It owns what every learned extractor shares: choosing the device, the thread count, resizing
to ``max_size`` and mapping keypoints back, inference mode, and the conversion to
``Features``. A subclass builds its network from a resolved weights file and turns a batch of
images into keypoints in *network pixels*: coordinates of the image the network saw, with
the centre of its top-left pixel at (0, 0), the convention of torch indexing and of kornia.
"""

from __future__ import annotations

import contextlib
from abc import abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import cv2
import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from rlocs_core.errors import InputError
from rlocs_core.features import Features
from rlocs_core.interfaces import LocalFeature
from rlocs_core.registry.devices import choose_device
from rlocs_core.registry.weights import WeightsFile, file_sha256, resolve_weights


class TorchPluginParams(BaseModel):
    """Parameters every plugin with a torch network takes; subclasses set ``weights``' default."""

    model_config = ConfigDict(extra="forbid")

    weights: str = Field(
        "", description="weights file, directory, or bare file name searched in $RLOCS_WEIGHTS "
        "then the torch hub cache (docs/learned-features.md)"
    )
    download: bool = Field(False, description="fetch the official file when it is not found")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="auto: CUDA when present")
    threads: int | None = Field(None, ge=1, description="torch CPU threads (process-wide)")


class LearnedFeatureParams(TorchPluginParams):
    """Parameters every learned local feature takes; subclasses set ``weights``' default."""

    max_size: int | None = Field(
        1024, ge=64, description="resize so the longer side is at most this; null: full size"
    )


@dataclass(frozen=True)
class Detections:
    """One image's network output: keypoints (N, 2) in network pixels, scores (N,),
    descriptors (N, D), all on any device."""

    keypoints: torch.Tensor
    scores: torch.Tensor
    descriptors: torch.Tensor


def resize_to_max_size(image: np.ndarray, max_size: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The image with its longer side at most ``max_size``, and the (x, y) scale new / old.

    INTER_AREA averages the pixels a target pixel covers (no aliasing). Like every OpenCV
    resize it maps continuous coordinates with pixel centres at i + 0.5 by the plain scale,
    so a point at X in the original is at X * scale in the result, in COLMAP convention.
    """
    height, width = image.shape[:2]
    if max_size is None or max(height, width) <= max_size:
        return image, np.ones(2)
    factor = max_size / max(height, width)
    size = (max(1, round(width * factor)), max(1, round(height * factor)))
    resized = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return resized, np.array([size[0] / width, size[1] / height])


def network_to_colmap(points: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Keypoints in network pixels of an image resized by ``scale`` (x, y) to full-resolution
    pixels in COLMAP convention.

    Network pixel u has its centre at u + 0.5 in COLMAP convention of the resized image; the
    resize scales COLMAP coordinates exactly, so the full-resolution point is (u + 0.5) / s.
    """
    return ((points + 0.5) / scale).astype(np.float32)


def prepare_torch(params: TorchPluginParams, weights_files: tuple[WeightsFile, ...]
                  ) -> tuple[torch.device, Path]:
    """Apply ``threads``, choose the device and resolve the weights file (the first of
    ``weights_files`` is the default): what every torch plugin does before building."""
    if params.threads is not None:
        torch.set_num_threads(params.threads)
    device = choose_device(params.device)
    return device, resolve_weights(params.weights, weights_files, weights_files[0],
                                   params.download)


def weights_contract_params(weights_files: tuple[WeightsFile, ...]) -> dict[str, Any] | str:
    """The defaults when the default weights file is found, else why not (the contract skips)."""
    try:
        resolve_weights(None, weights_files, weights_files[0])
    except InputError as error:
        return f"needs its weights: {error}"
    return {}


class TorchNetworkPlugin:
    """What every torch plugin with official weights shares, mixed into its plugin kind:
    threads, device and weights resolved at construction, the network built and put in
    evaluation mode, the weights' digest as identity, and a contract that skips without
    them. Subclasses set ``weights_files`` and implement ``build_network``."""

    #: the official weight files this plugin loads; the first is the default
    weights_files: ClassVar[tuple[WeightsFile, ...]] = ()

    def __init__(self, params: BaseModel | None = None) -> None:
        super().__init__(params)
        self.device, self.weights_path = prepare_torch(self.params, self.weights_files)
        self.network = self.build_network(self.weights_path).to(self.device).eval()

    def weights_identity(self) -> str:
        """The sha256 of the loaded weights: cached results never outlive their weights."""
        return file_sha256(self.weights_path)

    @classmethod
    def contract_params(cls) -> dict[str, Any] | str:
        """The defaults when the default weights file is found, else why not (skips)."""
        return weights_contract_params(cls.weights_files)

    @abstractmethod
    def build_network(self, weights: Path) -> torch.nn.Module:
        """The network with the weights of file ``weights`` loaded strictly."""


class TorchLocalFeature(TorchNetworkPlugin, LocalFeature):
    """A local feature computed by a torch network (see the module docstring)."""

    Params: ClassVar[type[BaseModel]] = LearnedFeatureParams

    @abstractmethod
    def detect(self, images: torch.Tensor) -> list[Detections]:
        """Detections of each image of a (B, 3, H, W) float batch, RGB in [0, 1]."""

    def extract(self, image: np.ndarray) -> Features:
        return self.extract_batch([image])[0]

    def extract_batch(self, images: list[np.ndarray]) -> list[Features]:
        """Features of several images; images of one size share a network call, so a caller
        with many same-size images (a mapping session) gets batched inference."""
        prepared = [resize_to_max_size(image, self.params.max_size) for image in images]
        results: list[Features | None] = [None] * len(images)
        for indices in _groups_by_shape([p[0] for p in prepared]):
            batch = np.stack([prepared[i][0] for i in indices])
            with self._inference():
                detections = self.detect(_to_tensor(batch, self.device))
            for i, found in zip(indices, detections, strict=True):
                results[i] = _to_features(found, prepared[i][1])
        return results  # type: ignore[return-value]

    def _inference(self) -> contextlib.AbstractContextManager[None]:
        return deterministic_inference()


@contextlib.contextmanager
def deterministic_inference() -> Iterator[None]:
    """Inference mode with deterministic cuDNN kernels."""
    # cuDNN's autotuner and its non-deterministic kernels would make two runs on one image
    # differ; CPU kernels are deterministic already.
    with torch.inference_mode(), torch.backends.cudnn.flags(
        enabled=True, benchmark=False, deterministic=True
    ):
        yield


def _groups_by_shape(images: list[np.ndarray]) -> list[list[int]]:
    groups: dict[tuple[int, ...], list[int]] = {}
    for index, image in enumerate(images):
        groups.setdefault(image.shape, []).append(index)
    return list(groups.values())


def _to_tensor(batch: np.ndarray, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB to (B, 3, H, W) float32 in [0, 1] on ``device``."""
    if batch.ndim == 3:  # grey images: the networks take RGB
        batch = np.repeat(batch[..., None], 3, axis=-1)
    tensor = torch.from_numpy(np.ascontiguousarray(batch)).to(device)
    return tensor.permute(0, 3, 1, 2).float().div_(255.0)


def _to_features(found: Detections, scale: np.ndarray) -> Features:
    """Full-resolution COLMAP keypoints, strongest first (a stable order: repeatable)."""
    scores = found.scores.float().cpu().numpy()
    order = np.argsort(-scores, kind="stable")
    keypoints = network_to_colmap(found.keypoints.float().cpu().numpy()[order], scale)
    descriptors = found.descriptors.float().cpu().numpy()[order]
    return Features(keypoints.reshape(-1, 2), scores[order].astype(np.float32),
                    np.ascontiguousarray(descriptors, dtype=np.float32))
