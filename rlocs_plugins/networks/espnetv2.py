"""ESPNetv2's network to the layout of EdgeNets and its checkpoint loading
(rlocs_plugins/espnetv2.py is the plugin), imported only when the plugin is built."""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from rlocs_core.errors import InputError
from rlocs_core.registry.weights import load_checkpoint, load_state_dict_strictly

# EdgeNets' espnetv2_config: channels per level for each scale s, blocks per level, the
# receptive-field limit of each level's EESP branches and their number.
_CHANNELS = {1.0: (32, 64, 128, 256), 2.0: (32, 128, 256, 512)}
_REPEATS = (3, 7)  # EESP blocks at levels 3 and 4
_RECEPTIVE_LIMIT = (13, 11, 9, 7)
_BRANCHES = 4


class _ConvBnAct(nn.Module):
    """espnet_utils' CBR: convolution, batch norm, PReLU as ``conv``, ``bn``, ``act``."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1,
                 groups: int = 1, act: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel, stride, (kernel - 1) // 2, bias=False,
                              groups=groups)
        self.bn = nn.BatchNorm2d(cout)
        self.act = nn.PReLU(cout) if act else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class _BnAct(nn.Module):
    """espnet_utils' BR: batch norm and PReLU as ``bn``, ``act``."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(channels)
        self.act = nn.PReLU(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(x))


class _DilatedDepthwise(nn.Module):
    """espnet_utils' CDilated for one EESP branch: a depth-wise dilated 3x3 as ``conv``."""

    def __init__(self, channels: int, stride: int, dilation: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, 3, stride, dilation, dilation=dilation,
                              groups=channels, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class _SeqConvBnAct(nn.Module):
    """cnn_utils' CBR (decoder): the same three layers, as a ``cbr`` Sequential."""

    def __init__(self, cin: int, cout: int, kernel: int, groups: int = 1) -> None:
        super().__init__()
        self.cbr = nn.Sequential(
            nn.Conv2d(cin, cout, kernel, 1, (kernel - 1) // 2, bias=False, groups=groups),
            nn.BatchNorm2d(cout), nn.PReLU(cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cbr(x)


class _SeqBnAct(nn.Module):
    """cnn_utils' BR (decoder): batch norm and PReLU as a ``br`` Sequential."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.br = nn.Sequential(nn.BatchNorm2d(channels), nn.PReLU(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.br(x)


class EESP(nn.Module):
    """Extremely Efficient Spatial Pyramid: reduce (grouped 1x1), split into ``branches``
    depth-wise dilated 3x3s with hierarchical fusion, merge (grouped 1x1), residual.

    ``downsample`` is the strided variant inside ``DownSampler``: it returns before the
    residual and the activation, which the down-sampler applies after concatenation.
    """

    def __init__(self, cin: int, cout: int, stride: int, branches: int, receptive_limit: int,
                 downsample: bool = False) -> None:
        super().__init__()
        width = cout // branches
        if width * branches != cout:
            raise ValueError(f"EESP: {cout} output channels do not split into {branches}")
        self.stride, self.downsample = stride, downsample
        self.proj_1x1 = _ConvBnAct(cin, width, 1, groups=branches)
        # Kernel sizes 3, 5, 7, ... up to the limit (then 3 again), sorted: dilation (k-1)/2.
        sizes = sorted(k if k <= receptive_limit else 3
                       for k in (3 + 2 * i for i in range(branches)))
        self.spp_dw = nn.ModuleList(
            _DilatedDepthwise(width, stride, (k - 1) // 2) for k in sizes)
        self.conv_1x1_exp = _ConvBnAct(cout, cout, 1, groups=branches, act=False)
        self.br_after_cat = _BnAct(cout)
        self.module_act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        reduced = self.proj_1x1(x)
        outputs = [self.spp_dw[0](reduced)]
        for branch in self.spp_dw[1:]:
            outputs.append(branch(reduced) + outputs[-1])  # hierarchical feature fusion
        expanded = self.conv_1x1_exp(self.br_after_cat(torch.cat(outputs, 1)))
        if self.downsample:
            return expanded
        if expanded.shape == x.shape:
            expanded = expanded + x
        return self.module_act(expanded)


class DownSampler(nn.Module):
    """Strided EESP concatenated with a 3x3 average pool of the input, plus the input image
    pooled to the same size and projected (input reinforcement), then PReLU."""

    def __init__(self, cin: int, cout: int, receptive_limit: int) -> None:
        super().__init__()
        self.eesp = EESP(cin, cout - cin, 2, _BRANCHES, receptive_limit, downsample=True)
        self.avg = nn.AvgPool2d(kernel_size=3, padding=1, stride=2)
        self.inp_reinf = nn.Sequential(_ConvBnAct(3, 3, 3), _ConvBnAct(3, cout, 1, act=False))
        self.act = nn.PReLU(cout)

    def forward(self, x: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        pooled = self.avg(x)
        output = torch.cat([pooled, self.eesp(x)], 1)
        while image.shape[-2:] != pooled.shape[-2:]:
            if image.shape[-2] <= pooled.shape[-2]:
                raise ValueError(f"input {tuple(image.shape[-2:])} does not pool to "
                                 f"{tuple(pooled.shape[-2:])}: each side must halve evenly at "
                                 "every stride-2 stage")
            image = F.avg_pool2d(image, kernel_size=3, padding=1, stride=2)
        return self.act(output + self.inp_reinf(image))


class EESPNetEncoder(nn.Module):
    """EdgeNets' ``EESPNet`` without level 5 and the classifier, as the segmentation model
    keeps it (``base_net``)."""

    def __init__(self, scale: float) -> None:
        super().__init__()
        channels = _CHANNELS[scale]
        self.level1 = _ConvBnAct(3, channels[0], 3, stride=2)
        self.level2_0 = DownSampler(channels[0], channels[1], _RECEPTIVE_LIMIT[0])
        self.level3_0 = DownSampler(channels[1], channels[2], _RECEPTIVE_LIMIT[1])
        self.level3 = nn.ModuleList(
            EESP(channels[2], channels[2], 1, _BRANCHES, _RECEPTIVE_LIMIT[2])
            for _ in range(_REPEATS[0]))
        self.level4_0 = DownSampler(channels[2], channels[3], _RECEPTIVE_LIMIT[2])
        self.level4 = nn.ModuleList(
            EESP(channels[3], channels[3], 1, _BRANCHES, _RECEPTIVE_LIMIT[3])
            for _ in range(_REPEATS[1]))

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        """The features at strides 2, 4, 8 and 16."""
        level1 = self.level1(image)
        level2 = self.level2_0(level1, image)
        level3 = self.level3_0(level2, image)
        for block in self.level3:
            level3 = block(level3)
        level4 = self.level4_0(level3, image)
        for block in self.level4:
            level4 = block(level4)
        return [level1, level2, level3, level4]


class EfficientPyramidPool(nn.Module):
    """The decoder's pyramid pooling: a 1x1 projection, a depth-wise 3x3 at five scales
    (2, 1.5, 1, 0.5, 0.1 of the map, at least 5 px), merged by a shuffled grouped 3x3."""

    scales = (2.0, 1.5, 1.0, 0.5, 0.1)

    def __init__(self, cin: int, projected: int, cout: int, last_layer_br: bool = True) -> None:
        super().__init__()
        count = len(self.scales)
        self.stages = nn.ModuleList(
            nn.Conv2d(projected, projected, 3, 1, 1, bias=False, groups=projected)
            for _ in self.scales)
        self.projection_layer = _SeqConvBnAct(cin, projected, 1)
        self.merge_layer = nn.Sequential(
            _SeqBnAct(projected * count), _ChannelShuffle(count),
            _SeqConvBnAct(projected * count, projected, 3, groups=projected),
            nn.Conv2d(projected, cout, 1, bias=not last_layer_br))
        self.br = _SeqBnAct(cout) if last_layer_br else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.projection_layer(x)
        height, width = x.shape[-2:]
        levels = []
        for scale, stage in zip(self.scales, self.stages, strict=True):
            size = (max(5, math.ceil(height * scale)), max(5, math.ceil(width * scale)))
            if scale < 1.0:
                level = F.interpolate(stage(F.adaptive_avg_pool2d(x, size)), (height, width),
                                      mode="bilinear", align_corners=True)
            elif scale > 1.0:
                level = F.adaptive_avg_pool2d(
                    stage(F.interpolate(x, size, mode="bilinear", align_corners=True)),
                    (height, width))
            else:
                level = stage(x)
            levels.append(level)
        out = self.merge_layer(torch.cat(levels, 1))
        return out if self.br is None else self.br(out)


class _ChannelShuffle(nn.Module):
    def __init__(self, groups: int) -> None:
        super().__init__()
        self.groups = groups

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, channels, height, width = x.shape
        x = x.view(batch, self.groups, channels // self.groups, height, width)
        return x.transpose(1, 2).reshape(batch, channels, height, width)


class EfficientPWConv(nn.Module):
    """An encoder feature projected for the decoder: a grouped 3x3 (gcd groups) gated by a
    global-pooled sigmoid weight per channel."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.wt_layer = nn.Sequential(nn.AdaptiveAvgPool2d(1),
                                      nn.Conv2d(cin, cout, 1, bias=False), nn.Sigmoid())
        self.expansion_layer = _SeqConvBnAct(cin, cout, 3, groups=math.gcd(cin, cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.expansion_layer(x) * self.wt_layer(x)


class ESPNetv2Segmentation(nn.Module):
    """EdgeNets' ``ESPNetv2Segmentation`` for Cityscapes (``dataset='city'``): the encoder,
    then three decoding steps (upsample x2, add the projected encoder feature, BN-PReLU,
    pyramid pooling) and class scores at the input's size."""

    # 20 classes: EdgeNets' Cityscapes list, the 19 train classes and background
    def __init__(self, scale: float, classes: int = 20) -> None:
        super().__init__()
        if scale not in _CHANNELS:
            raise ValueError(f"ESPNetv2 scale {scale} is not one of {sorted(_CHANNELS)}")
        self.base_net = EESPNetEncoder(scale)
        channels = _CHANNELS[scale]
        base = 16  # EdgeNets' dec_feat_dict['city']
        decoder = (4 * base, 3 * base, 2 * base, classes)
        projected = min(classes // 2, base)
        self.bu_dec_l1 = EfficientPyramidPool(channels[3], projected, decoder[0])
        self.bu_dec_l2 = EfficientPyramidPool(decoder[0], projected, decoder[1])
        self.bu_dec_l3 = EfficientPyramidPool(decoder[1], projected, decoder[2])
        self.bu_dec_l4 = EfficientPyramidPool(decoder[2], projected, decoder[3],
                                              last_layer_br=False)
        self.merge_enc_dec_l2 = EfficientPWConv(channels[2], decoder[0])
        self.merge_enc_dec_l3 = EfficientPWConv(channels[1], decoder[1])
        self.merge_enc_dec_l4 = EfficientPWConv(channels[0], decoder[2])
        self.bu_br_l2 = nn.Sequential(nn.BatchNorm2d(decoder[0]), nn.PReLU(decoder[0]))
        self.bu_br_l3 = nn.Sequential(nn.BatchNorm2d(decoder[1]), nn.PReLU(decoder[1]))
        self.bu_br_l4 = nn.Sequential(nn.BatchNorm2d(decoder[2]), nn.PReLU(decoder[2]))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, classes, H, W) scores of (B, 3, H, W) normalised images, H and W multiples
        of 16."""
        level1, level2, level3, level4 = self.base_net(images)
        out = self.bu_dec_l1(level4)
        steps = ((level3, self.merge_enc_dec_l2, self.bu_br_l2, self.bu_dec_l2),
                 (level2, self.merge_enc_dec_l3, self.bu_br_l3, self.bu_dec_l3),
                 (level1, self.merge_enc_dec_l4, self.bu_br_l4, self.bu_dec_l4))
        for feature, merge, norm, decode in steps:
            out = F.interpolate(out, scale_factor=2, mode="bilinear", align_corners=True)
            out = decode(norm(merge(feature) + out))
        return F.interpolate(out, size=images.shape[-2:], mode="bilinear", align_corners=True)


def load_espnetv2(path: Path, scale: float) -> ESPNetv2Segmentation:
    """The network of scale ``scale`` with the plain state dict of ``path`` loaded strictly."""
    state = load_checkpoint(path)
    if isinstance(state, dict) and "base_net.level2_0.act.weight" in state:
        found = {channels[1]: s for s, channels in _CHANNELS.items()}.get(
            int(state["base_net.level2_0.act.weight"].shape[0]))
        if found is not None and found != scale:
            raise InputError(f"weights file {path} holds ESPNetv2 s={found}, but the segmenter "
                             f"has scale: {scale}; set scale: {found} or give an s={scale} file")
    network = ESPNetv2Segmentation(scale)
    load_state_dict_strictly(network, state, path)
    return network


