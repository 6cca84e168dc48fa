# The long CPU run behind the shipped model tango-quick: the quick preset's networks
# (merged over it with --config), trained for many epochs instead of 15 minutes, with
# in-plane rotations and photometric augmentation, on 20,000 renders:
#
#   satpose render data/tango20k --train 20000 --size 960x600 --seed 2001 --workers 0
#   satpose train data/tango20k --preset quick --config configs/tango-quick-long.yaml \
#       --out runs/tango-quick          # rerun the same command to resume
data:
  workers: 1
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
optim:
  pose_every: 1  # both networks on every step
  epochs: 60
  warmup_fraction: 0.005
runtime:
  minutes: null
  fit_to_minutes: false
  threads: 1
  checkpoint_every: 200
