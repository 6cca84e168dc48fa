# The dual-channel transformer head with the hyperparameters the transformer study
# picked (docs/tuning.md: GP-UCB's stable optimum over 30 trials of
# `satpose tune transformer`, seed 0): learning rate 5.9e-4, dropout 0.098, one encoder
# and four decoder layers, in place of the quick preset's 1e-3, 0, 1 and 1. Retrained
# with them at 1,500 steps on tango-quick's frozen backbone, the transformer alone
# scored 0.634 against 0.683 (SPEED score, 500 test images, paired t-test p = 0.003)
# with a 3.1 deg lower mean rotation error but a 0.55 % higher mean relative translation
# error (docs/results.md). A new transformer head (another depth: optim.reinit) on the
# frozen backbone and keypoint head of --weights:
#   satpose train CROPS --config configs/fine-tune/transformer-tuned.yaml --weights RUN
data:
  batch_size: 32
  workers: 1
  augment:
    rotate_p: 0.0
    photometric_p: 0.5
model:
  pose:
    heads: [transformer, keypoints]
    input_size: [160, 160]
    dropout: 0.098
    num_encoder_layers: 1
    num_decoder_layers: 4
optim:
  lr: 5.9e-4
  steps: 1500
  warmup_fraction: 0.05
  min_lr_ratio: 0.02
  freeze: [backbone, keypoints]
  reinit: [transformer]
runtime:
  minutes: null
  fit_to_minutes: false
  val_every_steps: 500
  checkpoint_every: 100
  threads: 1
