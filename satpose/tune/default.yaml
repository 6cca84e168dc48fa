# satpose tune: the paper's search space (Sec. IV.D.7) over the quick training preset.
# Run:  satpose tune satpose/tune/default.yaml --data DATASET --study NAME --trials 30
space:
  lr:       {key: optim.lr, type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  dropout:  {key: model.pose.dropout, type: float, low: 0.0, high: 0.5}
  depth:    {key: model.pose.num_encoder_layers, type: int, low: 1, high: 6}
  # Optional, uncomment to search them too (keep every d_model divisible by every nhead):
  # d_model:      {key: model.pose.d_model, type: categorical, choices: [64, 128, 256]}
  # heads:        {key: model.pose.nhead, type: categorical, choices: [2, 4, 8]}
  # weight_decay: {key: optim.weight_decay, type: float, low: 1.0e-6, high: 1.0e-2, log: true}
  # batch_size:   {key: data.batch_size, type: categorical, choices: [8, 16, 32]}
objective:
  kind: train
  preset: quick
  overrides: {}          # fixed for every trial, e.g. {optim.epochs: 3}
  minutes: 20            # wall-time cap of each trial's training
sampler:
  name: gp-ucb           # gp-ucb (the paper), gp-ei, tpe, random
  seed: 0
  options: {beta: 2.0, n_startup_trials: 10}
study:
  trials: 30
  log_score: true
  heartbeat_interval: 30
  grace_period: 120
  max_retry: 2
