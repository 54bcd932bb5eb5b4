"""The paper's segmentation network (section III-B, Table 2): BiSeNetV2 with interlaced
sparse self-attention, ASPP, deformable convolutions and an ESPCN head, each switched by a
``BiSeNetV2Config`` field. Modules: ``config``, ``blocks`` (BiSeNetV2's layers), ``context``
(the added modules), ``heads``, ``network``, ``checkpoint``, ``inference``."""

from rlocs_core.segmentation.bisenetv2.checkpoint import load_network, save_checkpoint
from rlocs_core.segmentation.bisenetv2.config import BiSeNetV2Config
from rlocs_core.segmentation.bisenetv2.inference import predict_labels, predict_logits
from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2, normalise

__all__ = ["BiSeNetV2", "BiSeNetV2Config", "load_network", "normalise", "predict_labels",
           "predict_logits", "save_checkpoint"]
