# tango-quick, pose network stage 4: hard-example mining. The crops on which stage 3's
# network puts fewer than 6 keypoints within 4 px (too few for PnP) are repeated twice
# more (data.mine_copies), and the backbone and keypoint head fine-tuned on that pool for
# 3,000 steps of 32 at 5e-4.
data:
  batch_size: 32
  workers: 1
  mine_copies: 2
  mine_max_px: 4.0
  mine_min_good: 6
  augment:
    rotate_p: 1.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 5.0e-4
  steps: 3000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
  freeze: [transformer]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
