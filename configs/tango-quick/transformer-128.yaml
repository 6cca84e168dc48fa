# tango-quick, pose network stage 2: the paper's dual-channel transformer head trained on
# the frozen backbone and keypoint head of stage 1 (--weights), on the same crops
# (photometric augmentation only: the crop's pose is its label), 3,000 steps of 32.
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 0.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [128, 128]
optim:
  lr: 2.0e-3
  steps: 3000
  warmup_fraction: 0.05
  min_lr_ratio: 0.02
  freeze: [backbone, keypoints]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
