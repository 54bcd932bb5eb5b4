"""NetVLAD's network (rlocs_plugins/netvlad.py is the plugin and loads the checkpoints),
imported only when the plugin is built: the plugin module stays light for the registry."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.vgg import cfgs, make_layers

ENCODER_DIM = 512


class NetVLADLayer(nn.Module):
    """Soft-assignment VLAD: L2 per local descriptor, 1x1 conv + softmax over K clusters,
    residuals to the centroids summed per cluster, intra-normalised, flattened, L2."""

    def __init__(self, clusters: int = 64, dim: int = ENCODER_DIM, vladv2: bool = False):
        super().__init__()
        self.conv = nn.Conv2d(dim, clusters, kernel_size=1, bias=vladv2)
        self.centroids = nn.Parameter(torch.rand(clusters, dim))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, K*D) descriptors of (B, D, H, W) feature maps."""
        features = F.normalize(features, p=2, dim=1)
        assignment = F.softmax(self.conv(features).flatten(2), dim=1)  # (B, K, HW)
        flat = features.flatten(2)  # (B, D, HW)
        # sum_p a_kp (x_p - c_k) = (A X^T)_k - (sum_p a_kp) c_k
        vlad = torch.bmm(assignment, flat.transpose(1, 2))
        vlad = vlad - assignment.sum(-1, keepdim=True) * self.centroids[None]
        vlad = F.normalize(vlad, p=2, dim=2)
        return F.normalize(vlad.flatten(1), p=2, dim=1)


class NetVLADNet(nn.Module):
    """``encoder`` (VGG16 to conv5_3), ``pool`` (NetVLAD) and optional ``WPCA``: the module
    names of the checkpoints, so their ``state_dict`` loads without renaming."""

    def __init__(self, clusters: int = 64, vladv2: bool = False, pca_dim: int | None = None):
        super().__init__()
        self.encoder = nn.Sequential(*list(make_layers(cfgs["D"]).children())[:-2])
        self.pool = NetVLADLayer(clusters, ENCODER_DIM, vladv2)
        if pca_dim is not None:
            self.WPCA = nn.Sequential(
                nn.Conv2d(clusters * ENCODER_DIM, pca_dim, kernel_size=1), nn.Flatten())

    def forward(self, images: torch.Tensor, whiten: bool = True) -> torch.Tensor:
        """(B, D) unit descriptors of ImageNet-normalised (B, 3, H, W) images."""
        vlad = self.pool(self.encoder(images))
        if whiten and hasattr(self, "WPCA"):
            vlad = F.normalize(self.WPCA(vlad[:, :, None, None]), p=2, dim=1)
        return vlad
