# The tune config of this study, as run (satpose tune writes it at the start).
space:
  lr:
    key: optim.lr
    type: float
    low: 1.0e-05
    high: 0.01
    log: true
  dropout:
    key: model.pose.dropout
    type: float
    low: 0.0
    high: 0.5
    log: false
  encoder:
    key: model.pose.num_encoder_layers
    type: int
    low: 1.0
    high: 4.0
    log: false
  decoder:
    key: model.pose.num_decoder_layers
    type: int
    low: 1.0
    high: 4.0
    log: false
objective:
  kind: train
  data: crops160
  preset: quick
  config: null
  overrides:
    weights: tango-quick
    model.pose.heads:
    - transformer
    model.pose.input_size:
    - 160
    - 160
    optim.freeze:
    - backbone
    optim.reinit:
    - transformer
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
  minutes: 10.0
sampler:
  name: gp-ucb
  seed: 1
  options:
    beta: 2.0
    n_startup_trials: 10
study:
  trials: 30
  log_score: true
  heartbeat_interval: 30
  grace_period: 120
  max_retry: 2
  poll_seconds: 5.0
baseline:
  lr: 0.001
  dropout: 0.0
  encoder: 1
  decoder: 1
