# The long CPU run behind the shipped model tango-quick's detector: the quick
# preset's networks (merged over it with --config), the detector alone
# (optim.pose_every 0), its cosine schedule fitted to two hours of training, with
# in-plane rotations and photometric augmentation, on 20,000 renders:
#
#   satpose render data/tango20k --train 20000 --size 960x600 --seed 2001 --workers 0
#   satpose train data/tango20k --preset quick --config configs/tango-quick-detector.yaml \
#       --out runs/tango-quick-detector          # rerun the same command to resume
#
# The pose network of the shipped model comes from configs/tango-quick-long.yaml's run
# (the same networks): python -m satpose.zoo.ship ... --detector-from RUN
data:
  workers: 0  # one core: the data in the main process
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
optim:
  pose_every: 0
  epochs: 12  # an upper bound: the schedule is fitted to runtime.minutes
  warmup_fraction: 0.01
runtime:
  minutes: 120
  fit_to_minutes: true
  threads: 1
  checkpoint_every: 200
