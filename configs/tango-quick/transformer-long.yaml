# tango-quick's dual-channel transformer head trained for longer on the frozen rest of
# the shipped pose network (backbone and keypoint head untouched, so PnP's keypoints
# stay exactly as shipped): the crops of keypoints-domain.yaml (randomised and
# SPEED-like looks, two thirds SPEED-like), backgrounds swapped on half, random tone
# curves on 30 %, in-plane warps on all (the pose targets follow them), 24,000 steps of
# 32 at 1e-3 in one cosine. The shipped head had 1,500 steps on the mined pool.
#
#   satpose train CROPS --config configs/tango-quick/transformer-long.yaml \
#       --weights tango-quick --set data.backgrounds=BACKGROUNDS --out RUN
data:
  batch_size: 32
  workers: 1
  val_fraction: 0.025
  max_val_images: 500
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
  lr: 1.0e-3
  steps: 24000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
  freeze: [backbone, keypoints]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 2000
  checkpoint_every: 200
  threads: 1
