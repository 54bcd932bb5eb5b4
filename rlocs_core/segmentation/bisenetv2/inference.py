"""Labels from the paper's network for RGB uint8 images."""

from __future__ import annotations

import numpy as np
import torch

from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2, normalise


def image_tensor(image: np.ndarray, device: torch.device | str = "cpu") -> torch.Tensor:
    """(H, W, 3) RGB uint8 to the network's (1, 3, H, W) normalised input."""
    if image.ndim == 2:  # grey images: the network takes RGB
        image = np.repeat(image[..., None], 3, axis=-1)
    tensor = torch.from_numpy(np.ascontiguousarray(image)).to(device)
    return normalise(tensor.permute(2, 0, 1)[None].float().div_(255.0))


@torch.inference_mode()
def predict_logits(network: BiSeNetV2, image: np.ndarray,
                   size: tuple[int, int] | None = None) -> torch.Tensor:
    """(classes, H, W) logits of one image; bilinearly resized to ``size`` (H, W) if given."""
    device = next(network.parameters()).device
    logits = network(image_tensor(image, device))
    if size is not None and tuple(logits.shape[2:]) != tuple(size):
        logits = torch.nn.functional.interpolate(logits, size=size, mode="bilinear",
                                                 align_corners=False)
    return logits[0]


def predict_labels(network: BiSeNetV2, image: np.ndarray,
                   size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) uint8 train ids: the argmax of ``predict_logits``."""
    return predict_logits(network, image, size).argmax(0).to(torch.uint8).cpu().numpy()
