# Fine-tuning the pose network to another spacecraft (scripts/fine_tune_spacecraft.sh),
# stage 1: from a shipped model's weights (--weights tango-quick), the backbone and the
# keypoint head trained on 160-px crops of the new object (satpose render --crops
# --spacecraft DATA); the head's last layer starts afresh when the keypoint count
# differs. 8,000 steps of 32 at 2e-3 (68-91 minutes on one CPU core in the relay's
# runs; on the relay's first design 7.16 px against 12.10 px for 6,000 at 1e-3,
# docs/own_spacecraft.md); the transformer head is left for stage 2. Merged over the quick preset with --config.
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
  lr: 2.0e-3
  steps: 8000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
  freeze: [transformer]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
