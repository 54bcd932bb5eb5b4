"""SuperPoint local features (DeTone et al., CVPRW 2018), loading MagicLeap's checkpoint.

The network has the module names and shapes of ``SuperPointNet`` in MagicLeap's
``demo_superpoint.py``, so ``superpoint_v1.pth`` (a plain state dict) loads strictly. No copy
of that file can be had on the project's machines: the plugin is tested on its layout and on
random weights, and without the file it fails at construction saying where to get it.

Post-processing as in the demo and SuperGlue's port: a softmax over 65 channels per 8x8 cell
(the 65th is "no keypoint"), a full-resolution heatmap, max-pool non-maximum suppression of
radius 4 (SuperGlue's form; the demo's greedy grid NMS keeps nearly the same points), points
within 4 px of the border removed, threshold 0.005, the ``max_keypoints`` strongest, and
descriptors sampled bilinearly from the 1/8-resolution map and L2-normalised.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn

from rlocs_core.registry.weights import WeightsFile, load_checkpoint, load_state_dict_strictly
from rlocs_plugins.learned import Detections, LearnedFeatureParams, TorchLocalFeature

SUPERPOINT_WEIGHTS = (
    WeightsFile(
        "superpoint_v1.pth", "superpoint",
        "https://github.com/magicleap/SuperPointPretrainedNetwork/raw/master/superpoint_v1.pth",
        "52b6708629640ca883673b5d5c097c4ddad37d8048b33f09c8ca0d69db12c40e",
        "MagicLeap's SuperPointPretrainedNetwork repository",
        "MagicLeap licence: academic or non-commercial research use only",
    ),
)
CELL = 8
# ITU-R 601 luma weights, those of OpenCV's RGB2GRAY with which the demo reads images.
_LUMA = (0.299, 0.587, 0.114)


class SuperPointNet(nn.Module):
    """A VGG-style encoder to 1/8 resolution, a detector head (65 channels per cell) and a
    descriptor head (256-D); names as in MagicLeap's ``SuperPointNet``."""

    def __init__(self) -> None:
        super().__init__()
        widths = {"1": (1, 64), "2": (64, 64), "3": (64, 128), "4": (128, 128)}
        for block, (c_in, c_out) in widths.items():
            setattr(self, f"conv{block}a", nn.Conv2d(c_in, c_out, 3, padding=1))
            setattr(self, f"conv{block}b", nn.Conv2d(c_out, c_out, 3, padding=1))
        self.convPa = nn.Conv2d(128, 256, 3, padding=1)
        self.convPb = nn.Conv2d(256, CELL * CELL + 1, 1)
        self.convDa = nn.Conv2d(128, 256, 3, padding=1)
        self.convDb = nn.Conv2d(256, 256, 1)

    def forward(self, grey: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(heatmap (B, 8*Hc, 8*Wc) in [0, 1], coarse descriptors (B, 256, Hc, Wc) unit-norm)
        of grey images (B, 1, H, W) in [0, 1], with Hc = H // 8."""
        x = grey
        for block in "1234":
            x = F.relu(getattr(self, f"conv{block}a")(x))
            x = F.relu(getattr(self, f"conv{block}b")(x))
            if block != "4":
                x = F.max_pool2d(x, 2)
        logits = self.convPb(F.relu(self.convPa(x)))
        # Drop the "no keypoint" channel, then unfold each cell's 64 channels into 8x8 pixels
        # (channel r * 8 + c is pixel (r, c) of the cell, as in the demo's reshape).
        heatmap = F.pixel_shuffle(F.softmax(logits, dim=1)[:, :-1], CELL)[:, 0]
        descriptors = F.normalize(self.convDb(F.relu(self.convDa(x))), p=2, dim=1)
        return heatmap, descriptors


class SuperPointParams(LearnedFeatureParams):
    weights: str = Field("superpoint_v1.pth", description="superpoint_v1.pth or a path")
    nms_radius: int = Field(4, ge=0, description="non-maximum suppression radius, pixels")
    border: int = Field(4, ge=0, description="drop keypoints this close to the border")
    keypoint_threshold: float = Field(0.005, ge=0.0, le=1.0, description="min heatmap value")
    max_keypoints: int = Field(4096, ge=1, description="keep the N strongest")


class SuperPoint(TorchLocalFeature):
    """SuperPoint keypoints with 256-D unit descriptors."""

    name = "superpoint"
    Params = SuperPointParams
    weights_files = SUPERPOINT_WEIGHTS

    def build_network(self, weights: Path) -> nn.Module:
        network = SuperPointNet()
        load_state_dict_strictly(network, load_checkpoint(weights), weights)
        return network

    def detect(self, images: torch.Tensor) -> list[Detections]:
        luma = torch.tensor(_LUMA, device=images.device).view(1, 3, 1, 1)
        heatmap, coarse = self.network((images * luma).sum(1, keepdim=True))
        keep = self._peaks(heatmap)
        found = []
        for b in range(len(images)):
            y, x = keep[b].nonzero(as_tuple=True)
            scores = heatmap[b, y, x]
            best = torch.argsort(scores, descending=True, stable=True)
            best = best[: self.params.max_keypoints]
            points = torch.stack([x[best], y[best]], dim=1).float()
            found.append(Detections(points, scores[best], sample_descriptors(coarse[b], points)))
        return found

    def _peaks(self, heatmap: torch.Tensor) -> torch.Tensor:
        """Boolean (B, H, W): local maxima above the threshold, away from the border."""
        p = self.params
        window = 2 * p.nms_radius + 1
        pooled = F.max_pool2d(heatmap[:, None], window, stride=1, padding=p.nms_radius)[:, 0]
        keep = (heatmap == pooled) & (heatmap > p.keypoint_threshold)
        if p.border > 0:
            keep[:, : p.border] = False
            keep[:, -p.border :] = False
            keep[:, :, : p.border] = False
            keep[:, :, -p.border :] = False
        return keep


def sample_descriptors(coarse: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Unit descriptors (N, D) at ``points`` (N, 2), network pixels, from a (D, Hc, Wc) map
    with one cell per 8x8 pixels.

    With ``align_corners=False`` the map spans [0, 8 * Wc] in COLMAP coordinates (pixel
    centre u + 0.5), so a point's grid coordinate is 2 (u + 0.5) / (8 Wc) - 1.
    """
    extent = torch.tensor([coarse.shape[2], coarse.shape[1]], device=points.device) * CELL
    grid = (2 * (points + 0.5) / extent - 1).to(coarse.dtype)[None, None]
    sampled = F.grid_sample(coarse[None], grid, mode="bilinear", align_corners=False)
    return F.normalize(sampled[0, :, 0].T, p=2, dim=1)
