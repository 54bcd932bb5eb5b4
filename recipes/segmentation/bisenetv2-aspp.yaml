# Table 2, row 1: BiSeNetV2 + ASPP.
# Train: rlocs train segmenter --config bisenetv2-aspp --data CITYSCAPES --out runs/bisenetv2-aspp
# The schedule is BiSeNetV2's Cityscapes one (docs/segmentation.md); every key not
# given here takes its default (rlocs_core/segmentation/training.py: TrainingConfig).
network:
  aspp: true
  dcn: false
  espcn: false
  issa: false
iterations: 150000
batch_size: 16
optimizer: sgd
lr: 0.05
weight_decay: 0.0005
warmup_iterations: 1000
augment:
  crop: [512, 1024]
  scale_range: [0.25, 2.0]
  flip: true
