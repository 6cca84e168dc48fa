# Fine-tuning the pose network to another spacecraft (scripts/fine_tune_spacecraft.sh),
# stage 1: from a shipped model's weights (--weights tango-quick), the backbone and the
# keypoint head trained on 160-px crops cut from renders of the new object (satpose
# render --cut-from); the head's last layer starts afresh when the keypoint count
# differs. 6,000 steps of 32 at 1e-3 (about an hour on one CPU core); the transformer
# head is left for stage 2. Merged over the quick preset with --config.
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 1.0  # crops turned by any angle, zoomed and shifted a little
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
