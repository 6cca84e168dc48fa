# tango-quick's hard-example mining (mined-160.yaml) across looks, after a keypoint
# stage across looks (keypoints-domain.yaml): the crops of the mixed-look folder on
# which the starting weights put fewer than 6 keypoints within 4 px are repeated twice
# more, with keypoints-domain.yaml's background swaps, tone curves and warps; the
# transformer head kept as it is. 3,000 steps of 32 at 5e-4. Measured, not kept: it
# does not give back what the trained look loses (docs/training.md).
#
#   satpose train CROPS --config configs/tango-quick/mined-domain.yaml \
#       --weights KEYPOINT_STAGE_RUN --set data.backgrounds=BACKGROUNDS --out RUN
data:
  batch_size: 32
  workers: 1
  val_fraction: 0.025
  max_val_images: 500
  mine_copies: 2
  mine_max_px: 4.0
  mine_min_good: 6
  augment:
    rotate_p: 1.0
    photometric_p: 0.5
    background_p: 0.5
    style_p: 0.3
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
