# The detector of tango-quick fine-tuned on randomised renders (satpose render
# --appearance random: Earth families, materials, light and camera drawn per image) with
# background swaps (data.augment.background_p: the spacecraft composited by its mask
# over backgrounds of the random and the speed looks), the detector alone, on a cosine
# fitted to the minutes given:
#
#   satpose render data/rand20k --train 20000 --size 960x600 --seed 2601 \
#       --appearance random --backgrounds 2000
#   satpose train data/rand20k --config configs/tango-quick/detector-domain.yaml \
#       --weights tango-quick --set data.backgrounds=BACKGROUNDS --minutes 45 --out RUN
data:
  workers: 1
  val_fraction: 0.01
  augment:
    rotate_p: 0.5
    photometric_p: 0.3
    background_p: 0.5
model:
  detector:
    refine_passes: 1
    refine_scale: 1.4
optim:
  pose_every: 0
  detector_lr: 1.0e-3
  epochs: 12  # an upper bound: the schedule is fitted to the minutes
  warmup_fraction: 0.01
runtime:
  fit_to_minutes: true
  threads: 1
  checkpoint_every: 200
