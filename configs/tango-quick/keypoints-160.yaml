# tango-quick, pose network stage 3: the backbone and keypoint head of stage 2 fine-tuned
# at 160-px crops cut about the jittered true boxes of the detector's renders (satpose
# render --cut-from), 6,000 steps of 32 at 1e-3; the transformer head kept as it is.
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 1.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 1.0e-3
  steps: 6000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
  freeze: [transformer]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
