# tango-quick, pose network stage 1 (scripts/train_tango_quick.sh): the backbone and the
# keypoint head from random weights on 72,000 rendered 128-px crops (satpose render
# --crops), 26,000 steps of 32 on one cosine, in-plane rotations of the crops, the best
# by validation SPEED score on 500 crops of another seed (a crop without a PnP pose
# counted as 180 deg and 100 %). Merged over the quick preset with --config.
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 1.0  # crops turned by any angle, zoomed and shifted a little
    photometric_p: 0.5
model:
  pose:
    heads: [keypoints]
    input_size: [128, 128]
optim:
  lr: 2.0e-3
  steps: 26000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
