# tango-quick, detector stage 1 (scripts/train_tango_quick.sh): the quick preset's edge
# detector alone (optim.pose_every 0) from random weights on 20,000 of the 960x600
# renders, 6,737 steps of 16 on one cosine, in-plane rotations and photometric
# augmentation; the best validation mean IoU (100 held-out renders) kept.
data:
  workers: 0  # one core: the data in the main process
  val_fraction: 0.01
  max_train_images: 20000
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
optim:
  pose_every: 0
  steps: 6737
  warmup_fraction: 0.01
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 1125
  threads: 1
  checkpoint_every: 200
