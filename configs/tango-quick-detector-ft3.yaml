# The third fine-tune behind tango-quick's detector: the detector of
# configs/tango-quick-detector-ft2.yaml's run, trained on for 120 minutes at 3e-4 (a
# warm restart of the cosine) on 72,000 renders (that run's 52,000 and 20,000 of
# another seed, in one SPEED-layout folder), the detector alone:
#
#   satpose render data/tango20k_s4004 --train 20000 --size 960x600 --seed 4004 --workers 0
#   (data/det72k: the four sets' train images and labels in one folder)
#   satpose train data/det72k --preset quick --config configs/tango-quick-detector-ft3.yaml \
#       --weights tango-quick --out runs/tango-quick-detector-ft3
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
  detector_lr: 3.0e-4
  epochs: 12  # an upper bound: the schedule is fitted to runtime.minutes
  warmup_fraction: 0.01
runtime:
  minutes: 120
  fit_to_minutes: true
  threads: 1
  checkpoint_every: 200
