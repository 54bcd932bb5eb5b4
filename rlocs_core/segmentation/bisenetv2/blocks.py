"""BiSeNetV2's building blocks: detail branch, stem, gather-and-expand, context embedding,
bilateral guided aggregation (Yu et al., "BiSeNet V2", IJCV 2021, Table 1 and Fig. 4-6)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ConvBNReLU(nn.Sequential):
    """Conv2d without bias, batch norm, ReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3,
                 stride: int = 1, dilation: int = 1, groups: int = 1) -> None:
        padding = dilation * (kernel_size // 2)
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding, dilation,
                      groups, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )


def conv_bn(in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1,
            groups: int = 1) -> nn.Sequential:
    """Conv2d without bias and batch norm, no activation."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size, stride, kernel_size // 2,
                  groups=groups, bias=False),
        nn.BatchNorm2d(out_channels),
    )


class DetailBranch(nn.Sequential):
    """Wide, shallow: three stages to 1/8 resolution, 64-64-128 channels."""

    def __init__(self) -> None:
        super().__init__(
            ConvBNReLU(3, 64, stride=2), ConvBNReLU(64, 64),
            ConvBNReLU(64, 64, stride=2), ConvBNReLU(64, 64), ConvBNReLU(64, 64),
            ConvBNReLU(64, 128, stride=2), ConvBNReLU(128, 128), ConvBNReLU(128, 128),
        )


class StemBlock(nn.Module):
    """To 1/4 resolution fast: a strided conv, then a conv path and a max-pool path fused."""

    def __init__(self, out_channels: int = 16) -> None:
        super().__init__()
        self.conv = ConvBNReLU(3, out_channels, stride=2)
        self.left = nn.Sequential(ConvBNReLU(out_channels, out_channels // 2, 1),
                                  ConvBNReLU(out_channels // 2, out_channels, stride=2))
        self.right = nn.MaxPool2d(3, 2, 1)
        self.fuse = ConvBNReLU(2 * out_channels, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return self.fuse(torch.cat([self.left(x), self.right(x)], dim=1))


class GatherExpand(nn.Module):
    """Gather-and-expand layer: 3x3 conv, depthwise expansion (x6), 1x1 projection, residual.

    With ``stride`` 2 the expansion has two depthwise convs (the first strided) and the
    shortcut is a strided depthwise conv plus a 1x1 conv. ``gather`` replaces the first 3x3
    conv (a deformable one when the paper's DCN is on).
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1,
                 expansion: int = 6, gather: nn.Module | None = None) -> None:
        super().__init__()
        mid = in_channels * expansion
        self.gather = gather if gather is not None else ConvBNReLU(in_channels, in_channels)
        if stride == 1:
            self.expand = nn.Sequential(conv_bn(in_channels, mid, groups=in_channels),
                                        nn.ReLU(inplace=True))
            self.shortcut: nn.Module = nn.Identity()
        else:
            self.expand = nn.Sequential(
                conv_bn(in_channels, mid, stride=2, groups=in_channels),
                conv_bn(mid, mid, groups=mid), nn.ReLU(inplace=True))
            self.shortcut = nn.Sequential(
                conv_bn(in_channels, in_channels, stride=2, groups=in_channels),
                conv_bn(in_channels, out_channels, 1))
        self.project = conv_bn(mid, out_channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = self.project(self.expand(self.gather(x)))
        return F.relu(features + self.shortcut(x))


class ContextEmbedding(nn.Module):
    """Global average pooling, added back to the features, then a 3x3 conv."""

    def __init__(self, channels: int = 128) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(channels)
        self.pooled = ConvBNReLU(channels, channels, 1)
        self.last = ConvBNReLU(channels, channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pooled(self.bn(x.mean(dim=(2, 3), keepdim=True)))
        return self.last(x + pooled)


class GuidedAggregation(nn.Module):
    """Bilateral guided aggregation: each branch gates the other at its own resolution
    (detail 1/8, semantic 1/32); the two gated maps are summed at 1/8 and fused by a conv."""

    def __init__(self, channels: int = 128) -> None:
        super().__init__()
        self.detail_keep = nn.Sequential(conv_bn(channels, channels, groups=channels),
                                         nn.Conv2d(channels, channels, 1, bias=False))
        self.detail_down = nn.Sequential(conv_bn(channels, channels, stride=2),
                                         nn.AvgPool2d(3, 2, 1))
        self.semantic_up = conv_bn(channels, channels)
        self.semantic_keep = nn.Sequential(conv_bn(channels, channels, groups=channels),
                                           nn.Conv2d(channels, channels, 1, bias=False))
        self.fuse = ConvBNReLU(channels, channels)

    def forward(self, detail: torch.Tensor, semantic: torch.Tensor) -> torch.Tensor:
        size = detail.shape[2:]
        guide_up = F.interpolate(self.semantic_up(semantic), size=size, mode="bilinear",
                                 align_corners=False)
        high = self.detail_keep(detail) * torch.sigmoid(guide_up)
        low = self.detail_down(detail) * torch.sigmoid(self.semantic_keep(semantic))
        low = F.interpolate(low, size=size, mode="bilinear", align_corners=False)
        return self.fuse(high + low)


class SumAggregation(nn.Module):
    """The aggregation layer switched off: detail + upsampled semantic features, a 3x3 conv."""

    def __init__(self, channels: int = 128) -> None:
        super().__init__()
        self.fuse = ConvBNReLU(channels, channels)

    def forward(self, detail: torch.Tensor, semantic: torch.Tensor) -> torch.Tensor:
        semantic = F.interpolate(semantic, size=detail.shape[2:], mode="bilinear",
                                 align_corners=False)
        return self.fuse(detail + semantic)
