# Plain BiSeNetV2 (Yu et al. 2020): the reference below the paper's Table 2.
# Train: rlocs train segmenter --config bisenetv2-baseline --data CITYSCAPES --out runs/bisenetv2-baseline
# The schedule is BiSeNetV2's Cityscapes one (docs/segmentation.md); every key not
# given here takes its default (rlocs_core/segmentation/training.py: TrainingConfig).
network:
  aspp: false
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
