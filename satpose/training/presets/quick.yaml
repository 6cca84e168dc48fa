# CPU preset: learns in at most 15 minutes on 2 cores at low resolution.
# Small crops (128 px) and detector input (80 x 128) keep a step cheap; the
# EfficientNet-B0 backbone and the dual-channel transformer are the paper's,
# narrowed (d_model 64, one encoder and one decoder layer per channel).
seed: 0
data:
  crop_scale: 1.25
  crop_jitter: 0.1
  batch_size: 16
  workers: 1
  val_fraction: 0.1
  max_val_images: 100
  augment:
    enabled: true
    blur_sigma: 1.0
    noise_var: 0.0022
    blur_noise_p: 0.5
    photometric_p: 0.3
model:
  pose:
    backbone: efficientnet_b0
    input_size: [128, 128]
    level_t: 3
    level_r: 4
    d_model: 64
    nhead: 4
    num_encoder_layers: 1
    num_decoder_layers: 1
    dim_feedforward: 128
    dropout: 0.0
    num_queries: 4
    head_hidden: 128
    head_dropout: 0.0
  detector:
    backbone: tinynet_e
    input_size: [80, 128]
    channels: 32
optim:
  lr: 2.0e-3
  weight_decay: 1.0e-4
  schedule: cosine
  warmup_fraction: 0.03
  epochs: 8
  grad_clip: 5.0
runtime:
  device: auto
  amp: true
  minutes: 15
  checkpoint_every: 100
  log_every: 10
