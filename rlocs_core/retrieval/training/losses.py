"""ArcFace: additive angular margin softmax (Deng et al., CVPR 2019)."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional


class ArcFaceHead(nn.Module):
    """Class centres on the unit sphere and the ArcFace loss of a batch of embeddings.

    The logit of the true class is ``scale * cos(theta + margin)``, the others ``scale *
    cos(theta_j)``. Past ``theta = pi - margin`` the target logit continues as ``cos(theta)
    - margin * sin(margin)`` (insightface's choice), so it keeps falling with theta instead
    of turning back up where ``cos(theta + margin)`` would.
    """

    def __init__(self, dim: int, num_classes: int, scale: float = 30.0,
                 margin: float = 0.15) -> None:
        super().__init__()
        if num_classes < 2:
            raise ValueError("ArcFace needs at least two classes")
        self.weight = nn.Parameter(torch.empty(num_classes, dim))
        nn.init.xavier_uniform_(self.weight)
        self.scale = scale
        self.margin = margin

    def logits(self, embeddings: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """(B, classes) scaled logits with the margin applied to each row's true class."""
        cosine = functional.linear(functional.normalize(embeddings, dim=1),
                                   functional.normalize(self.weight, dim=1))
        # acos has an infinite gradient at +-1
        cosine = cosine.clamp(-1.0 + 1e-7, 1.0 - 1e-7)
        true = cosine.gather(1, labels[:, None])
        theta = torch.acos(true)
        with_margin = torch.where(theta <= math.pi - self.margin,
                                  torch.cos(theta + self.margin),
                                  true - self.margin * math.sin(self.margin))
        return self.scale * cosine.scatter(1, labels[:, None], with_margin)

    def forward(self, embeddings: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """The mean ArcFace loss of ``embeddings`` (B, dim) with class ``labels`` (B,)."""
        return functional.cross_entropy(self.logits(embeddings, labels), labels)
