# Table 2 of the paper: the segmentation network's modules switched on one by one (ASPP, then
# DCN, ESPCN, ISA), mIoU over the 19 Cityscapes classes and milliseconds per 1024x512 image;
# below them the pretrained segmenters the project ships (the comparison of the paper's
# Table 2-2). Only the rows' segmenters matter here. The BiSeNetV2 rows load checkpoints
# written by `rlocs train segmenter` with those modules on (docs/segmentation.md): the training
# configs recipes/segmentation/bisenetv2-{aspp,aspp-dcn,aspp-dcn-espcn,full}.yaml, e.g.
#   rlocs train segmenter --config bisenetv2-aspp --data DIR --out checkpoints/bisenetv2-aspp
# writes the checkpoint the first row reads (paths relative to the working directory). The
# Cityscapes test labels are hidden (the benchmark server scores them), so there is no
# test-mIoU column; the data is a Cityscapes-layout directory (leftImg8bit/, gtFine/).
#   rlocs ablate table2 --data cityscapes=CITYSCAPES_DIR
name: table2
title: Segmentation mIoU and speed by module
mirrors: "Table 2 (module ablation on Cityscapes) and Table 2-2 (comparison)"
metric:
  kind: segmentation_miou
rows:
  - label: ASPP
    recipe: default
    set: ["segmenter.plugin=bisenetv2", "segmenter.params.weights=checkpoints/bisenetv2-aspp"]
  - label: ASPP + DCN
    recipe: default
    set: ["segmenter.plugin=bisenetv2", "segmenter.params.weights=checkpoints/bisenetv2-aspp-dcn"]
  - label: ASPP + DCN + ESPCN
    recipe: default
    set: ["segmenter.plugin=bisenetv2",
          "segmenter.params.weights=checkpoints/bisenetv2-aspp-dcn-espcn"]
  - label: ASPP + DCN + ESPCN + ISA
    recipe: default
    set: ["segmenter.plugin=bisenetv2",
          "segmenter.params.weights=checkpoints/bisenetv2-full"]
  - label: ESPNetv2 (s=2.0)
    recipe: default
    set: ["segmenter.plugin=espnetv2", "segmenter.params.scale=2.0"]
  - label: DeepLab MobileNet-EdgeTPU
    recipe: default
    set: ["segmenter.plugin=deeplab_edgetpu"]
columns:
  - {group: Cityscapes, label: val mIoU, data: cityscapes, split: val}
  - {group: Cityscapes, label: Time, data: cityscapes, split: val, show: ms}
