"""The modules the paper adds to BiSeNetV2's semantic branch: deformable convolution (Dai et
al. 2017), ASPP (Chen et al. 2018) and interlaced sparse self-attention (Huang et al. 2019)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import DeformConv2d

from rlocs_core.segmentation.bisenetv2.blocks import ConvBNReLU


class DeformConvBNReLU(nn.Module):
    """3x3 deformable convolution, batch norm, ReLU; a plain conv predicts the offsets.

    The offset conv starts at zero, so training starts from the regular 3x3 sampling grid
    (as Dai et al. initialise it) and learns where to move the samples.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        padding = kernel_size // 2
        self.offset = nn.Conv2d(in_channels, 2 * kernel_size * kernel_size, kernel_size,
                                padding=padding)
        nn.init.zeros_(self.offset.weight)
        nn.init.zeros_(self.offset.bias)
        self.conv = DeformConv2d(in_channels, out_channels, kernel_size, padding=padding,
                                 bias=False)
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x, self.offset(x))), inplace=True)


class ASPP(nn.Module):
    """Atrous spatial pyramid pooling: a 1x1 conv, three atrous 3x3 convs and image pooling
    in parallel, concatenated and projected back to ``channels``."""

    def __init__(self, channels: int, rates: tuple[int, ...], dropout: float = 0.1) -> None:
        super().__init__()
        self.branches = nn.ModuleList(
            [ConvBNReLU(channels, channels, 1)]
            + [ConvBNReLU(channels, channels, 3, dilation=rate) for rate in rates])
        self.pooled = ConvBNReLU(channels, channels, 1)
        self.project = nn.Sequential(
            ConvBNReLU((len(rates) + 2) * channels, channels, 1), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = self.pooled(x.mean(dim=(2, 3), keepdim=True)).expand(-1, -1, *x.shape[2:])
        return self.project(torch.cat([branch(x) for branch in self.branches] + [pooled], 1))


class SelfAttention(nn.Module):
    """Dot-product self-attention over all positions of a (B, C, h, w) map."""

    def __init__(self, channels: int, key_channels: int) -> None:
        super().__init__()
        self.query = nn.Sequential(ConvBNReLU(channels, key_channels, 1),
                                   ConvBNReLU(key_channels, key_channels, 1))
        self.key = nn.Sequential(ConvBNReLU(channels, key_channels, 1),
                                 ConvBNReLU(key_channels, key_channels, 1))
        self.value = nn.Conv2d(channels, channels, 1)
        self.out = ConvBNReLU(channels, channels, 1)
        self.scale = key_channels ** -0.5

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = x.shape
        query = self.query(x).flatten(2).transpose(1, 2)
        key = self.key(x).flatten(2)
        value = self.value(x).flatten(2).transpose(1, 2)
        weights = torch.softmax(query @ key * self.scale, dim=-1)
        context = (weights @ value).transpose(1, 2).reshape(batch, channels, height, width)
        return self.out(context)


class InterlacedSparseSelfAttention(nn.Module):
    """ISSA: the H x W map is cut into a grid of ``block`` = (ph, pw) blocks.

    Long-range attention first runs among the positions that sit at the same place in every
    block (ph x pw groups, each spanning the whole map); short-range attention then runs
    inside each block. Two sparse attentions give every position a path to every other at
    the cost of O(N (N/(ph pw) + ph pw)) instead of O(N^2). The map is zero-padded to a
    multiple of the block size and cropped back; the input is concatenated with the
    attention output and fused by a 1x1 conv (ISANet's head).
    """

    def __init__(self, channels: int, key_channels: int, block: tuple[int, int]) -> None:
        super().__init__()
        self.block = block
        self.long_range = SelfAttention(channels, key_channels)
        self.short_range = SelfAttention(channels, key_channels)
        self.fuse = ConvBNReLU(2 * channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = x.shape
        ph, pw = self.block
        rows, cols = math.ceil(height / ph), math.ceil(width / pw)
        pad_h, pad_w = rows * ph - height, cols * pw - width
        padded = F.pad(x, (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2))
        # (B, C, rows, ph, cols, pw): position (r ph + i, c pw + j) is place (i, j) of block (r, c)
        grid = padded.view(batch, channels, rows, ph, cols, pw)
        spread = grid.permute(0, 3, 5, 1, 2, 4).reshape(batch * ph * pw, channels, rows, cols)
        spread = self.long_range(spread).view(batch, ph, pw, channels, rows, cols)
        local = spread.permute(0, 4, 5, 3, 1, 2).reshape(batch * rows * cols, channels, ph, pw)
        local = self.short_range(local).view(batch, rows, cols, channels, ph, pw)
        attended = local.permute(0, 3, 1, 4, 2, 5).reshape(batch, channels, rows * ph, cols * pw)
        attended = attended[:, :, pad_h // 2:pad_h // 2 + height, pad_w // 2:pad_w // 2 + width]
        return self.fuse(torch.cat([x, attended], dim=1))
