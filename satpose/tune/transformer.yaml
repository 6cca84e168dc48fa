# satpose tune's transformer study: the stage the paper tunes, the dual-channel
# transformer, trained on the frozen backbone of the shipped model `tango-quick` (its
# keypoint head left out, the transformer from random weights, so that its depth can
# change), a fixed number of steps on 160-px crops; the score is the transformer's own
# validation SPEED score (no PnP: the network has no keypoint head in these trials).
# The hyperparameters are the paper's (Sec. IV.D.7: learning rate, dropout, depth of the
# transformer layers, here the encoder's and the decoder's); the ranges are satpose's.
# Data: a crop folder, e.g. `satpose render CROPS --crops 8000 --crop-size 160`, with
# held-out validation crops (objective.overrides' data.val_data, or 10 % of CROPS).
# Run:   satpose tune transformer --data CROPS --study NAME
# Worst case: printed before the first trial (30 trials of 200 steps: about 1 min each
# on one CPU core).
space:
  lr:       {key: optim.lr, type: float, low: 1.0e-5, high: 1.0e-2, log: true}
  dropout:  {key: model.pose.dropout, type: float, low: 0.0, high: 0.5}
  encoder:  {key: model.pose.num_encoder_layers, type: int, low: 1, high: 4}
  decoder:  {key: model.pose.num_decoder_layers, type: int, low: 1, high: 4}
objective:
  kind: train
  preset: quick
  overrides:
    weights: tango-quick
    model.pose.heads: [transformer]
    model.pose.input_size: [160, 160]
    optim.freeze: [backbone]
    optim.reinit: [transformer]
    optim.steps: 200
    optim.warmup_fraction: 0.05
    optim.min_lr_ratio: 0.02
    data.batch_size: 32
    data.max_val_images: 400
    data.augment.photometric_p: 0.5
    runtime.val_every_steps: 200
    runtime.checkpoint_every: 100
    runtime.fine_tune_p: 1.0
    runtime.threads: 1
  minutes: 10             # a guard far above the 200 steps' time: the steps set the budget
sampler:
  name: gp-ucb            # gp-ucb (the paper's GP + UCB), gp-ei, tpe, random
  seed: 0
  options: {beta: 2.0, n_startup_trials: 10}
study:
  trials: 30
  log_score: true
  heartbeat_interval: 30
  grace_period: 120
  max_retry: 2
# the quick preset's own values (what a run without tuning gets), measured beside the study
baseline: {lr: 1.0e-3, dropout: 0.0, encoder: 1, decoder: 1}
