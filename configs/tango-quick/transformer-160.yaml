# tango-quick, pose network stage 5: the dual-channel transformer head (from stage 2,
# carried through stages 3 and 4) trained on the frozen rest of stage 4, on the mined
# pool, 1,500 steps of 32 at 5e-4.
data:
  batch_size: 32
  workers: 1
  mine_copies: 2
  mine_max_px: 4.0
  mine_min_good: 6
  augment:
    rotate_p: 0.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 5.0e-4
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
