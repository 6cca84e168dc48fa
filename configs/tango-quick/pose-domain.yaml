# The pose network of tango-quick fine-tuned end to end (backbone, keypoint head and the
# dual-channel transformer head together, both losses) on 160-px crops cut from
# randomised renders (satpose render --appearance random, then --cut-from), with
# background swaps by the crops' masks, on a cosine fitted to the minutes given:
#
#   satpose render data/crops-rand160 --cut-from data/rand20k --crop-size 160 --seed 31
#   satpose train data/crops-rand160 --config configs/tango-quick/pose-domain.yaml \
#       --weights tango-quick --set data.backgrounds=BACKGROUNDS --minutes 35 --out RUN
data:
  batch_size: 32
  workers: 1
  val_fraction: 0.025
  max_val_images: 500
  augment:
    rotate_p: 0.0  # as measured (warps of the transformer's targets came later)
    photometric_p: 0.5
    background_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 5.0e-4
  epochs: 10  # an upper bound: the schedule is fitted to the minutes
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
runtime:
  fit_to_minutes: true
  val_every_steps: 250
  checkpoint_every: 100
  threads: 1
