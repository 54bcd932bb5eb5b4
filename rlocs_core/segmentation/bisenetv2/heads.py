"""Segmentation heads: BiSeNetV2's bilinear x8 head, the paper's ESPCN head, booster heads."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from rlocs_core.segmentation.bisenetv2.blocks import ConvBNReLU


class BilinearHead(nn.Module):
    """BiSeNetV2's head: 3x3 conv, dropout, 1x1 classifier, bilinear upsampling x8."""

    def __init__(self, in_channels: int, mid_channels: int, num_classes: int,
                 dropout: float) -> None:
        super().__init__()
        self.conv = ConvBNReLU(in_channels, mid_channels)
        self.drop = nn.Dropout(dropout)
        self.classify = nn.Conv2d(mid_channels, num_classes, 1)

    def forward(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        logits = self.classify(self.drop(self.conv(x)))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)


class ESPCNHead(nn.Module):
    """The paper's head: 3x3 conv and dropout as BiSeNetV2's, then ESPCN's sub-pixel
    convolution (a 1x1 conv to 16 x ``espcn_channels`` and a x4 pixel shuffle: 1/8 to 1/2
    resolution with learned upsampling filters), a 3x3 classifier and bilinear x2.

    The sub-pixel conv is 1x1 rather than ESPCN's 3x3: on the 1024-channel head features a
    3x3 one would cost about 4x the whole baseline network's FLOPs.
    """

    def __init__(self, in_channels: int, mid_channels: int, num_classes: int, dropout: float,
                 espcn_channels: int) -> None:
        super().__init__()
        self.conv = ConvBNReLU(in_channels, mid_channels)
        self.drop = nn.Dropout(dropout)
        self.subpixel = nn.Sequential(
            nn.Conv2d(mid_channels, 16 * espcn_channels, 1, bias=False), nn.PixelShuffle(4),
            nn.BatchNorm2d(espcn_channels), nn.ReLU(inplace=True))
        self.classify = nn.Conv2d(espcn_channels, num_classes, 3, padding=1)

    def forward(self, x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        logits = self.classify(self.subpixel(self.drop(self.conv(x))))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)


class BoosterHead(BilinearHead):
    """An auxiliary head on a semantic stage (BiSeNetV2's booster training strategy)."""

    def __init__(self, in_channels: int, num_classes: int, dropout: float) -> None:
        super().__init__(in_channels, 128, num_classes, dropout)
