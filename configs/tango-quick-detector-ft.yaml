# The fine-tune behind tango-quick's detector: the detector of
# configs/tango-quick-detector.yaml's run, trained on for 55 minutes at a quarter of
# its learning rate on 32,000 renders (its 20,000 and 12,000 of another seed, in one
# SPEED-layout folder), the detector alone:
#
#   satpose render data/tango12k --train 12000 --size 960x600 --seed 2002 --workers 0
#   (data/det32k: both sets' train images and labels in one folder)
#   satpose train data/det32k --preset quick --config configs/tango-quick-detector-ft.yaml \
#       --weights runs/tango-quick-detector --out runs/tango-quick-detector-ft
#
# Then: python -m satpose.zoo.ship POSE_RUN tango-quick --detector-from RUN
data:
  workers: 0  # one core: the data in the main process
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
model:
  detector:
    refine_passes: 1  # as the run it starts from
optim:
  pose_every: 0
  detector_lr: 1.0e-3  # the preset's 4e-3 from random weights; a quarter to go on
  epochs: 12  # an upper bound: the schedule is fitted to runtime.minutes
  warmup_fraction: 0.01
runtime:
  minutes: 55
  fit_to_minutes: true
  threads: 1
  checkpoint_every: 200
