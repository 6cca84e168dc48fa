# tango-quick's backbone and keypoint head fine-tuned across looks (the domain gap):
# 160-px crops cut from renders of the randomised appearance and of the SPEED-like one
# (satpose render --appearance random / speed, then --cut-from into one crop folder),
# the spacecraft composited over other backgrounds on half the crops (by their masks),
# random tone curves (style randomisation) on 30 %, in-plane warps on all; the
# transformer head kept as it is (its own stage follows: transformer-160.yaml).
# 5,000 steps of 32 at 5e-4 (52 minutes measured on one CPU core beside other jobs).
# Its validation crops are of the trained looks, where the start is already good: the
# run kept the start (docs/training.md); give data.val_data crops of the looks to gain.
#
#   satpose train CROPS --config configs/tango-quick/keypoints-domain.yaml \
#       --weights tango-quick --set data.backgrounds=BACKGROUNDS --out RUN
data:
  batch_size: 32
  workers: 1
  val_fraction: 0.025
  max_val_images: 500
  augment:
    rotate_p: 1.0
    photometric_p: 0.5
    background_p: 0.5
    style_p: 0.3
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
optim:
  lr: 5.0e-4
  steps: 5000
  warmup_fraction: 0.02
  min_lr_ratio: 0.02
  freeze: [transformer]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
