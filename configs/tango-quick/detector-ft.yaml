# tango-quick, detector stages 2-4: the detector of the stage before (--weights) trained
# on for optim.steps more steps at optim.detector_lr (each a warm restart of the
# cosine) on all the renders, the detector alone; the script sets the steps and rate of
# each stage (5,716 at 1e-3, 6,430 at 5e-4, 12,073 at 3e-4) with --set.
data:
  workers: 0
  val_fraction: 0.01
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
model:
  detector:
    refine_passes: 1
    refine_scale: 1.4  # the refinement window (inference and validation): 1.4x the box
optim:
  pose_every: 0
  detector_lr: 1.0e-3
  steps: 5716
  warmup_fraction: 0.01
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 1500
  threads: 1
  checkpoint_every: 200
  fine_tune_p: 1.0  # a stage keeps its best validation, as the shipped model's did
