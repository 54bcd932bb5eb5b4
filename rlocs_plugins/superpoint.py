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
from typing import TYPE_CHECKING

from pydantic import Field

from rlocs_core.registry.weights import WeightsFile, load_checkpoint, load_state_dict_strictly
from rlocs_plugins.learned import Detections, LearnedFeatureParams, TorchLocalFeature

if TYPE_CHECKING:
    import torch

SUPERPOINT_WEIGHTS = (
    WeightsFile(
        "superpoint_v1.pth", "superpoint",
        "https://github.com/magicleap/SuperPointPretrainedNetwork/raw/master/superpoint_v1.pth",
        "52b6708629640ca883673b5d5c097c4ddad37d8048b33f09c8ca0d69db12c40e",
        "MagicLeap's SuperPointPretrainedNetwork repository",
        "MagicLeap licence: academic or non-commercial research use only",
    ),
)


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

    def build_network(self, weights: Path) -> torch.nn.Module:
        from rlocs_plugins.networks.superpoint import SuperPointNet

        network = SuperPointNet()
        load_state_dict_strictly(network, load_checkpoint(weights), weights)
        return network

    def detect(self, images: torch.Tensor) -> list[Detections]:
        from rlocs_plugins.networks.superpoint import detect

        return detect(self.network, images, self.params)
