"""ResNet-GeM: the global descriptor network of the paper's section III-A.

A torchvision ResNet trunk (no ImageNet weights: built with ``weights=None``), generalised-mean
pooling, a fully connected reduction to ``dim`` followed by BatchNorm1d, then L2
normalisation. Images enter as RGB in [0, 1]; the ImageNet mean and standard deviation are
applied inside, so a trunk initialised from torchvision's ImageNet weights by a user sees the
input it was trained on.

Checkpoints written by :func:`save_network` are a plain dict (``format``, ``config``,
``state_dict``) that ``torch.load(weights_only=True)`` reads; :func:`load_network` builds the
network from ``config`` and loads the state dict strictly.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torchvision
from torch import nn
from torch.nn import functional

from rlocs_core.errors import InputError

CHECKPOINT_FORMAT = "rlocs.resnet_gem"
CHECKPOINT_VERSION = 1
#: 50 and 101 are the paper's trunks; 18 and 34 are accepted for fast tests and small runs.
DEPTHS = (18, 34, 50, 101)
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class NetworkConfig:
    """What defines the network's layout (and so its state-dict keys and shapes)."""

    depth: int = 50
    dim: int = 512
    gem_p: float = 3.0
    learn_p: bool = False

    def __post_init__(self) -> None:
        if self.depth not in DEPTHS:
            raise InputError(f"ResNet depth {self.depth} is not one of {DEPTHS}")
        if self.dim < 1 or self.gem_p <= 0:
            raise InputError(f"dim must be >= 1 and gem_p > 0 (got {self.dim}, {self.gem_p})")


class GeM(nn.Module):
    """Generalised mean over the spatial positions, (B, C, H, W) -> (B, C).

    ``p`` is a learned parameter or a fixed buffer; either way the state-dict key is ``p``,
    so checkpoints of both kinds share one layout.
    """

    def __init__(self, p: float = 3.0, learnable: bool = False, eps: float = 1e-6) -> None:
        super().__init__()
        initial = torch.tensor([float(p)])
        if learnable:
            self.p = nn.Parameter(initial)
        else:
            self.register_buffer("p", initial)
        self.eps = eps

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        p = self.p.clamp(min=1.0)  # below 1 the mean stops favouring strong activations
        return features.clamp(min=self.eps).pow(p).mean(dim=(-2, -1)).pow(1.0 / p)


class ResNetGeM(nn.Module):
    """ResNet trunk -> GeM -> Linear -> BatchNorm1d -> L2 normalisation."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        trunk = getattr(torchvision.models, f"resnet{config.depth}")(weights=None)
        channels = trunk.fc.in_features
        # Only the convolutional layers are used; keeping torchvision's names for them lets
        # a torchvision ResNet state dict (without fc) initialise the trunk.
        del trunk.fc, trunk.avgpool
        self.backbone = trunk
        self.pool = GeM(config.gem_p, config.learn_p)
        self.fc = nn.Linear(channels, config.dim)
        self.bn = nn.BatchNorm1d(config.dim)
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1),
                             persistent=False)

    def feature_map(self, images: torch.Tensor) -> torch.Tensor:
        """(B, C, h, w) activations of the last block for (B, 3, H, W) RGB in [0, 1]."""
        t = self.backbone
        x = (images - self.mean) / self.std
        x = t.maxpool(t.relu(t.bn1(t.conv1(x))))
        return t.layer4(t.layer3(t.layer2(t.layer1(x))))

    def embed(self, images: torch.Tensor) -> torch.Tensor:
        """(B, dim) descriptors before normalisation."""
        return self.bn(self.fc(self.pool(self.feature_map(images))))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, dim) L2-normalised descriptors."""
        return functional.normalize(self.embed(images), dim=1)


def save_network(network: ResNetGeM, path: Path) -> None:
    """Write the plugin's checkpoint (config + state dict) atomically."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": asdict(network.config),
        "state_dict": {k: v.detach().cpu() for k, v in network.state_dict().items()},
    }
    atomic_torch_save(payload, Path(path))


def atomic_torch_save(payload: Any, path: Path) -> None:
    """``torch.save`` through a temporary file: a kill leaves the old file or the new one."""
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save(payload, temporary)
    os.replace(temporary, path)


def read_network_config(payload: Any, path: Path) -> NetworkConfig:
    """The config of a checkpoint dict read from ``path``; ``InputError`` if it is not one."""
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise InputError(
            f"weights file {path} is not a ResNet-GeM checkpoint (a dict with format "
            f"{CHECKPOINT_FORMAT!r}, config and state_dict, as `rlocs train retrieval` writes)"
        )
    config = payload.get("config")
    fields = set(NetworkConfig.__dataclass_fields__)
    if not isinstance(config, dict) or set(config) != fields:
        raise InputError(f"weights file {path}: its config must have exactly the keys "
                         f"{sorted(fields)}, got {config!r}")
    return NetworkConfig(**config)


def load_network(path: Path) -> ResNetGeM:
    """The network of a checkpoint written by :func:`save_network`, loaded strictly."""
    from rlocs_core.registry.weights import load_checkpoint, load_state_dict_strictly

    payload = load_checkpoint(Path(path))
    network = ResNetGeM(read_network_config(payload, Path(path)))
    load_state_dict_strictly(network, payload.get("state_dict"), Path(path))
    return network
