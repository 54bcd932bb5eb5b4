"""R2D2's networks and extraction (rlocs_plugins/r2d2.py is the plugin and loads the
checkpoints), imported only when the plugin is built: the plugin module stays light."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import NamedTuple, Protocol

import torch
import torch.nn.functional as F
from torch import nn

from rlocs_core.errors import InputError
from rlocs_plugins.learned import Detections


class Extraction(Protocol):
    """What extraction reads of the plugin's params (``R2D2Params``)."""

    top_k: int
    min_size: int
    scale_factor: float
    reliability_threshold: float
    repeatability_threshold: float


# ImageNet statistics: naver's norm_RGB, which the checkpoints were trained with.
_RGB_MEAN = (0.485, 0.456, 0.406)
_RGB_STD = (0.229, 0.224, 0.225)


class _Conv(NamedTuple):
    """One ``PatchNet._add_conv`` call: a convolution and what follows it."""

    channels: int
    kernel: int = 3
    stride: int = 1
    norm: bool = True
    relu: bool = True
    pool: int = 1


def _quad_layers(dim: int, mchan: int, relu22: bool, first_pool: int) -> list[_Conv]:
    """The L2-Net trunk with the final 8x8 convolution replaced by three 2x2 ones; the fast
    variant max-pools after the third convolution instead of striding there."""
    third_stride = 1 if first_pool > 1 else 2
    return [
        _Conv(8 * mchan), _Conv(8 * mchan),
        _Conv(16 * mchan, stride=third_stride, pool=first_pool), _Conv(16 * mchan),
        _Conv(32 * mchan, stride=2), _Conv(32 * mchan),
        _Conv(32 * mchan, kernel=2, stride=2, relu=relu22),
        _Conv(32 * mchan, kernel=2, stride=2, relu=relu22),
        _Conv(dim, kernel=2, stride=2, norm=False, relu=False),
    ]


class R2D2Net(nn.Module):
    """``Quad_L2Net_ConfCFS`` (``downsample == 1``) or ``Fast_Quad_L2Net_ConfCFS``.

    Strides become dilations (naver's ``dilated=True``), so the maps keep the input's size;
    the fast variant pools once and upsamples at the end. Module names and order are
    naver's (``ops.N``, ``clf``, ``sal``): their state dicts load without renaming.
    """

    def __init__(self, dim: int = 128, mchan: int = 4, relu22: bool = False,
                 downsample: int = 1) -> None:
        super().__init__()
        self.ops = nn.ModuleList()
        dilation = 1
        channels = 3
        for layer in _quad_layers(dim, mchan, relu22, downsample):
            padding = (layer.kernel - 1) * dilation // 2
            self.ops.append(nn.Conv2d(channels, layer.channels, layer.kernel,
                                      padding=padding, dilation=dilation))
            # As in naver's code, a stride dilates the layers after it, not this one.
            dilation *= layer.stride
            if layer.norm:
                self.ops.append(nn.BatchNorm2d(layer.channels, affine=False))
            if layer.relu:
                self.ops.append(nn.ReLU(inplace=True))
            if layer.pool > 1:
                self.ops.append(nn.MaxPool2d(layer.pool))
            channels = layer.channels
        if downsample > 1:
            self.ops.append(nn.Upsample(scale_factor=downsample, mode="bilinear",
                                        align_corners=False))
        self.clf = nn.Conv2d(dim, 2, kernel_size=1)  # reliability: 2-way softmax
        self.sal = nn.Conv2d(dim, 1, kernel_size=1)  # repeatability: softplus, as trained

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(descriptors (B,D,H,W) unit-norm, reliability (B,1,H,W), repeatability (B,1,H,W))
        of ImageNet-normalised RGB images."""
        x = images
        for op in self.ops:
            x = op(x)
        reliability = F.softmax(self.clf(x**2), dim=1)[:, 1:2]
        repeatability = F.softplus(self.sal(x**2))
        return F.normalize(x, p=2, dim=1), reliability, repeatability / (1 + repeatability)


_CONSTRUCTORS = {"Quad_L2Net_ConfCFS": 1, "Fast_Quad_L2Net_ConfCFS": 2}
_CONSTRUCTOR_ARGUMENTS = {"dim", "mchan", "relu22", "downsample_factor"}


def network_from_constructor(text: str, path: Path) -> R2D2Net:
    """The network a checkpoint's ``net`` string names, e.g. ``Quad_L2Net_ConfCFS()``.

    naver's extract.py ``eval``s this string; it is parsed here instead, so a checkpoint can
    name only the two known architectures with literal keyword arguments.
    """
    try:
        call = ast.parse(text.strip(), mode="eval").body
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name) or call.args:
            raise ValueError("not a call with keyword arguments only")
        arguments = {k.arg: ast.literal_eval(k.value) for k in call.keywords}
        downsample = _CONSTRUCTORS[call.func.id]
    except (SyntaxError, ValueError, KeyError) as error:
        raise InputError(
            f"weights file {path} names the network {text!r} ({error}); this plugin builds "
            f"{' and '.join(_CONSTRUCTORS)} only"
        ) from error
    unknown = set(arguments) - _CONSTRUCTOR_ARGUMENTS
    if unknown:
        raise InputError(f"weights file {path}: network {text!r} has arguments this plugin "
                         f"does not know: {sorted(unknown)}")
    downsample = arguments.pop("downsample_factor", downsample)
    return R2D2Net(downsample=downsample, **arguments)


def detect(network: R2D2Net, images: torch.Tensor, params: Extraction) -> list[Detections]:
    """R2D2's detections of a (B, 3, H, W) float batch, RGB in [0, 1], over a pyramid."""
    mean = torch.tensor(_RGB_MEAN, device=images.device).view(1, 3, 1, 1)
    std = torch.tensor(_RGB_STD, device=images.device).view(1, 3, 1, 1)
    per_level = [_detect_level(network, level, images.shape[-2:], params)
                 for level in _pyramid((images - mean) / std, params)]
    return [_best(list(found), params.top_k) for found in zip(*per_level, strict=True)]


def _pyramid(images: torch.Tensor, params: Extraction) -> list[torch.Tensor]:
    """Levels from the input down by ``scale_factor`` while the longer side stays at
    least ``min_size``; like extract.py, each level is resized from the one before."""
    height, width = images.shape[-2:]
    p = params
    levels, scale, level = [], 1.0, images
    while scale + 0.001 >= p.min_size / max(height, width):
        levels.append(level)
        scale /= p.scale_factor
        size = (round(height * scale), round(width * scale))
        level = F.interpolate(level, size, mode="bilinear", align_corners=False)
    return levels or [images]


def _detect_level(network: R2D2Net, level: torch.Tensor, full_size: torch.Size,
                  params: Extraction) -> list[Detections]:
    descriptors, reliability, repeatability = network(level)
    p = params
    maxima = repeatability == F.max_pool2d(repeatability, 3, stride=1, padding=1)
    maxima &= (repeatability >= p.repeatability_threshold)
    maxima &= (reliability >= p.reliability_threshold)
    # Pixel centres map exactly between levels: (u + 0.5) * W / w - 0.5.
    ratio = torch.tensor([full_size[1] / level.shape[-1], full_size[0] / level.shape[-2]],
                         device=level.device)
    found = []
    for b in range(len(level)):
        y, x = maxima[b, 0].nonzero(as_tuple=True)
        points = (torch.stack([x, y], dim=1).float() + 0.5) * ratio - 0.5
        scores = reliability[b, 0, y, x] * repeatability[b, 0, y, x]
        found.append(Detections(points, scores, descriptors[b, :, y, x].T))
    return found


def _best(levels: list[Detections], top_k: int) -> Detections:
    scores = torch.cat([d.scores for d in levels])
    best = torch.argsort(scores, descending=True, stable=True)[:top_k]
    return Detections(torch.cat([d.keypoints for d in levels])[best], scores[best],
                      torch.cat([d.descriptors for d in levels])[best])
