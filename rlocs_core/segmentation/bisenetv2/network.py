"""The paper's segmentation network: BiSeNetV2 with ASPP, DCN, ISSA and the ESPCN head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from rlocs_core.segmentation.bisenetv2.blocks import (
    ContextEmbedding,
    DetailBranch,
    GatherExpand,
    GuidedAggregation,
    StemBlock,
    SumAggregation,
)
from rlocs_core.segmentation.bisenetv2.config import BiSeNetV2Config
from rlocs_core.segmentation.bisenetv2.context import (
    ASPP,
    DeformConvBNReLU,
    InterlacedSparseSelfAttention,
)
from rlocs_core.segmentation.bisenetv2.heads import BilinearHead, BoosterHead, ESPCNHead

#: the semantic branch's total stride: inputs are padded to a multiple of it
STRIDE = 32
#: ImageNet statistics: inputs are RGB in [0, 1], normalised by these
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
#: channels of the semantic stages S1-S2 (stem), S3, S4, S5
SEMANTIC_CHANNELS = (16, 32, 64, 128)


def _stage(in_channels: int, out_channels: int, repeats: int, deformable: bool) -> nn.Sequential:
    """One semantic stage: a strided GE layer, then ``repeats`` GE layers of stride 1."""
    def gather(channels: int) -> nn.Module | None:
        return DeformConvBNReLU(channels, channels) if deformable else None

    layers = [GatherExpand(in_channels, out_channels, 2, gather=gather(in_channels))]
    layers += [GatherExpand(out_channels, out_channels, gather=gather(out_channels))
               for _ in range(repeats)]
    return nn.Sequential(*layers)


class SemanticBranch(nn.Module):
    """Narrow and deep: stem to 1/4, GE stages to 1/32, the paper's context modules
    (ISSA, then ASPP, when on) and the context embedding block. Returns the features of
    every stage (for the booster heads), the last one the branch's output."""

    def __init__(self, config: BiSeNetV2Config) -> None:
        super().__init__()
        c2, c3, c4, c5 = SEMANTIC_CHANNELS
        deformable = set(config.dcn_stages) if config.dcn else set()
        self.stem = StemBlock(c2)
        self.s3 = _stage(c2, c3, 1, 3 in deformable)
        self.s4 = _stage(c3, c4, 1, 4 in deformable)
        self.s5 = _stage(c4, c5, 3, 5 in deformable)
        context: list[nn.Module] = []
        if config.issa:
            context.append(InterlacedSparseSelfAttention(c5, config.issa_key_channels,
                                                         config.issa_block))
        if config.aspp:
            context.append(ASPP(c5, config.aspp_rates, config.dropout))
        self.context = nn.Sequential(*context)
        self.embedding = ContextEmbedding(c5)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        s2 = self.stem(x)
        s3 = self.s3(s2)
        s4 = self.s4(s3)
        s5 = self.s5(s4)
        return [s2, s3, s4, s5, self.embedding(self.context(s5))]


class BiSeNetV2(nn.Module):
    """Logits (N, classes, H, W) of a normalised (N, 3, H, W) batch (see ``normalise``).

    Any H, W: the input is zero-padded at the bottom and right to a multiple of 32 and the
    logits cropped back. ``forward(x, with_aux=True)`` also returns the booster heads' logits
    (training); they are absent when ``config.aux_heads`` is false.
    """

    def __init__(self, config: BiSeNetV2Config | None = None) -> None:
        super().__init__()
        self.config = config = config or BiSeNetV2Config()
        self.detail = DetailBranch()
        self.semantic = SemanticBranch(config)
        self.aggregation = GuidedAggregation(128) if config.aggregation == "bga" \
            else SumAggregation(128)
        if config.espcn:
            self.head: nn.Module = ESPCNHead(128, config.head_channels, config.num_classes,
                                             config.dropout, config.espcn_channels)
        else:
            self.head = BilinearHead(128, config.head_channels, config.num_classes,
                                     config.dropout)
        self.boosters = nn.ModuleList(
            [BoosterHead(c, config.num_classes, config.dropout) for c in SEMANTIC_CHANNELS]
            if config.aux_heads else [])

    def forward(self, x: torch.Tensor, with_aux: bool = False
                ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        height, width = x.shape[2:]
        padded = F.pad(x, (0, -width % STRIDE, 0, -height % STRIDE))
        size = (padded.shape[2], padded.shape[3])
        semantic = self.semantic(padded)
        features = self.aggregation(self.detail(padded), semantic[-1])
        logits = self.head(features, size)[:, :, :height, :width]
        if not with_aux:
            return logits
        aux = [booster(stage, size)[:, :, :height, :width]
               for booster, stage in zip(self.boosters, semantic[:-1], strict=False)]
        return logits, aux


def normalise(images: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) RGB floats in [0, 1] to the network's input (ImageNet mean and std)."""
    mean = torch.tensor(MEAN, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    std = torch.tensor(STD, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    return (images - mean) / std
