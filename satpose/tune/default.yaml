# satpose tune's default: the hyperparameters the paper tunes (Sec. IV.D.7: learning rate,
# dropout, depth of the transformer layers, here the encoder's) over the quick training
# preset. The ranges are satpose's: the paper gives none.
# Run:   satpose tune default --data DATASET --study NAME
# Edit:  satpose tune default --print-config > tune.yaml; satpose tune tune.yaml ...
# Worst case: 30 trials x 20 min = 10 h of training, plus each trial's set-up and last
# validation (satpose tune prints it before the first trial).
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
  minutes: 20            # wall-time cap of each trial's training (or --trial-minutes)
sampler:
  name: gp-ucb           # gp-ucb (the paper's GP + UCB), gp-ei, tpe, random
  seed: 0
  # beta is satpose's (the paper gives none); 10 random starting trials as in its pseudocode
  options: {beta: 2.0, n_startup_trials: 10}
study:
  trials: 30             # satpose's default (the paper's pseudocode runs 100 iterations)
  log_score: true        # minimise log(score): satpose's choice
  heartbeat_interval: 30
  grace_period: 120
  max_retry: 2
# the quick preset's own values (what a run without tuning gets), measured beside the study
baseline: {lr: 1.0e-3, dropout: 0.0, depth: 1}
