# Fine-tuning to another spacecraft, stage 2: the dual-channel transformer head (the
# fallback when PnP finds no pose) trained for the new object on the frozen backbone
# and keypoint head of stage 1, 1,500 steps of 32 at 1e-3 (a few minutes on one core).
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 0.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 1.0e-3
  steps: 1500
  warmup_fraction: 0.05
  min_lr_ratio: 0.02
  freeze: [backbone, keypoints]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
