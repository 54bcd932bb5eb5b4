"""Entry-point module of the built-in plugins (``[project.entry-points.rlocs]``)."""

from rlocs_core.hookspecs import hookimpl
from rlocs_plugins.bisenetv2 import BiSeNetV2Segmenter
from rlocs_plugins.deeplab_edgetpu import DeepLabEdgeTPU
from rlocs_plugins.densevlad import DenseVLAD
from rlocs_plugins.espnetv2 import ESPNetv2
from rlocs_plugins.hybrid import HybridFeature, HybridMatcher
from rlocs_plugins.kornia_features import Aliked, Disk
from rlocs_plugins.label_images import LabelImages
from rlocs_plugins.lightglue import LightGlueAliked
from rlocs_plugins.local_vlad import LocalFeatureVLAD
from rlocs_plugins.mnn_matcher import MutualNearestNeighbourMatcher
from rlocs_plugins.netvlad import NetVLAD
from rlocs_plugins.observation_filters import (
    ReprojectionFilter,
    SemanticConsistencyFilter,
    VisibilityConeFilter,
)
from rlocs_plugins.opencv_pnp import OpenCVPnPSolver
from rlocs_plugins.precomputed import PrecomputedGlobalDescriptor
from rlocs_plugins.pycolmap_pnp import PycolmapPoseSolver
from rlocs_plugins.r2d2 import R2D2
from rlocs_plugins.resnet_gem import ResNetGem
from rlocs_plugins.sift import OpenCVSift
from rlocs_plugins.superpoint import SuperPoint


@hookimpl
def rlocs_plugin_classes() -> list[type]:
    return [OpenCVSift, MutualNearestNeighbourMatcher, DenseVLAD, PycolmapPoseSolver,
            OpenCVPnPSolver, PrecomputedGlobalDescriptor, VisibilityConeFilter,
            SemanticConsistencyFilter, ReprojectionFilter, LabelImages,
            R2D2, SuperPoint, Aliked, Disk, LightGlueAliked, HybridFeature, HybridMatcher,
            ESPNetv2, DeepLabEdgeTPU, ResNetGem, NetVLAD, BiSeNetV2Segmenter, LocalFeatureVLAD]
