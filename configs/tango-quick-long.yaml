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
model:
  detector:  # the edge detector (box edges as 1-D distributions) on MobileNetV3-small
    name: edge_detector
    backbone: mobilenetv3_small_100
    input_size: [160, 256]
    levels: [1, 2, 3, 4]
    channels: 48
    refine_passes: 1
    refine_scale: 2.0
    refine_train_fraction: 0.5
    refine_train_fill: [0.2, 0.7]  # as the run was started (the quick preset's differ)
    input_gamma: 1.0
    mask_head: false
    min_confidence: 0.25
optim:
  detector_lr: null
  epochs: 60
  warmup_fraction: 0.005
runtime:
  minutes: null
  fit_to_minutes: false
  threads: 1
  checkpoint_every: 200
