# tango-quick's pose network trained end to end across looks: backbone, keypoint head
# and dual-channel transformer head together (both losses: the keypoints kept while the
# transformer learns), the backbone at a fifth of the heads' rate. The crops of
# keypoints-domain.yaml (randomised and SPEED-like looks, backgrounds swapped on half,
# random tone curves on 30 %), in-plane warps on all: the transformer's pose targets
# follow the warps (docs/training.md, "Training on crops").
#
#   satpose train CROPS --config configs/tango-quick/end-to-end-domain.yaml \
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
  lr: 5.0e-4
  backbone_lr: 1.0e-4
  steps: 5000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 1000
  checkpoint_every: 100
  threads: 1
