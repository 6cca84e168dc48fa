# Fine-tuning to another spacecraft, stage 3: the detector of the shipped model
# (--weights tango-quick) trained alone on full renders of the new object, 2,000 steps
# at 5e-4 (1,199.7 s on one CPU core for the relay), the best validation kept.
data:
  workers: 0
  val_fraction: 0.02
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
model:
  detector:
    refine_passes: 1
    refine_scale: 1.4
optim:
  pose_every: 0
  detector_lr: 5.0e-4
  steps: 2000
  warmup_fraction: 0.02
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 1000
  threads: 1
  checkpoint_every: 200
  fine_tune_p: 1.0
