"""The configuration of the paper's network: BiSeNetV2 and the modules it adds.

Each module of the paper's Table 2 is one switch, so every row of the table is a config
(``recipes/segmentation/*.yaml``). With every switch off this is plain BiSeNetV2 (Yu et al.
2020): detail branch, semantic branch, bilateral guided aggregation, a bilinear x8 head.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

#: how to get a checkpoint, there being no published weights
TRAIN_HINT = "train one with `rlocs train segmenter --data DIR --out OUT` (it writes OUT/model.pt)"


class BiSeNetV2Config(BaseModel):
    """What to build. Saved in every checkpoint, so a checkpoint rebuilds its own network."""

    model_config = ConfigDict(extra="forbid")

    num_classes: int = Field(19, ge=1, description="output classes (Cityscapes train ids: 19)")
    aspp: bool = Field(False, description="ASPP on the semantic branch's 1/32 features")
    aspp_rates: tuple[int, int, int] = Field(
        (3, 6, 9), description="ASPP atrous rates; DeepLab's (6, 12, 18) at stride 16, halved "
        "for the semantic branch's stride 32")
    dcn: bool = Field(False, description="deformable 3x3 convolutions in the semantic backbone")
    dcn_stages: tuple[Literal[3, 4, 5], ...] = Field(
        (4, 5), description="semantic stages whose gather-and-expand layers get deformable "
        "convolutions (S3 1/8, S4 1/16, S5 1/32)")
    issa: bool = Field(False, description="interlaced sparse self-attention on the 1/32 features")
    issa_block: tuple[int, int] = Field(
        (4, 4), description="(rows, columns) of the interlaced partition: long-range attention "
        "among positions this far apart, then short-range attention inside blocks this big")
    issa_key_channels: int = Field(64, ge=1, description="query/key channels of the attention")
    aggregation: Literal["bga", "sum"] = Field(
        "bga", description="bga: bilateral guided aggregation; sum: detail + upsampled semantic "
        "features (the layer switched off)")
    espcn: bool = Field(False, description="head: ESPCN sub-pixel x4, 3x3 conv, bilinear x2 "
                        "(false: 1x1 conv and bilinear x8)")
    espcn_channels: int = Field(32, ge=1, description="channels after the x4 pixel shuffle")
    head_channels: int = Field(1024, ge=1, description="channels of the head's 3x3 conv")
    aux_heads: bool = Field(True, description="BiSeNetV2's booster heads on the semantic stages "
                            "(used in training; inference ignores them)")
    dropout: float = Field(0.1, ge=0.0, lt=1.0, description="dropout before the classifier")
