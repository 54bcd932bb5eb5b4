"""SuperPoint's network and post-processing (rlocs_plugins/superpoint.py is the plugin),
imported only when the plugin is built: the plugin module stays light for the registry."""

from __future__ import annotations

from typing import Protocol

import torch
import torch.nn.functional as F
from torch import nn

from rlocs_plugins.learned import Detections

CELL = 8
# ITU-R 601 luma weights, those of OpenCV's RGB2GRAY with which the demo reads images.
_LUMA = (0.299, 0.587, 0.114)


class PostProcessing(Protocol):
    """What detection reads of the plugin's params (``SuperPointParams``)."""

    nms_radius: int
    border: int
    keypoint_threshold: float
    max_keypoints: int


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


def detect(network: SuperPointNet, images: torch.Tensor, params: PostProcessing
           ) -> list[Detections]:
    """SuperPoint's detections of a (B, 3, H, W) float batch, RGB in [0, 1]."""
    luma = torch.tensor(_LUMA, device=images.device).view(1, 3, 1, 1)
    heatmap, coarse = network((images * luma).sum(1, keepdim=True))
    keep = _peaks(heatmap, params)
    found = []
    for b in range(len(images)):
        y, x = keep[b].nonzero(as_tuple=True)
        scores = heatmap[b, y, x]
        best = torch.argsort(scores, descending=True, stable=True)
        best = best[: params.max_keypoints]
        points = torch.stack([x[best], y[best]], dim=1).float()
        found.append(Detections(points, scores[best], sample_descriptors(coarse[b], points)))
    return found


def _peaks(heatmap: torch.Tensor, params: PostProcessing) -> torch.Tensor:
    """Boolean (B, H, W): local maxima above the threshold, away from the border."""
    p = params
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
