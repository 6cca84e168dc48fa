seed: 0
weights: null
data:
  crop_scale: 1.25
  crop_jitter: 0.1
  batch_size: 16
  workers: 1
  train_split: train
  val_split: null
  val_fraction: 0.1
  max_train_images: null
  max_val_images: 100
  hist_match_target: null
  augment:
    enabled: true
    blur_sigma: 1.0
    noise_var: 0.0022
    blur_noise_p: 0.5
    photometric_p: 0.0
    rotate_p: 0.0
    max_rotate_deg: 180.0
model:
  pose:
    name: dual_transformer
    heads:
    - transformer
    - keypoints
    keypoints:
      levels:
      - 1
      - 2
      - 3
      - 4
      channels: 64
      sigma: 4.0
      tta_turns: 4
      retry_crop_scales:
      - 1.1
      - 2.0
      recrop: true
    backbone: mobilenetv3_small_100
    in_chans: 1
    input_size:
    - 160
    - 160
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
    norm_first: true
    drop_path_rate: 0.0
  detector:
    name: edge_detector
    backbone: mobilenetv3_small_100
    in_chans: 1
    input_size:
    - 160
    - 256
    levels:
    - 1
    - 2
    - 3
    - 4
    channels: 48
    drop_path_rate: 0.0
    refine_passes: 1
    refine_scale: 1.4
    refine_train_fraction: 0.5
    refine_train_fill:
    - 0.45
    - 0.8
    min_confidence: 0.1
    tta_flips: true
    input_gamma: 0.5
    mask_head: true
optim:
  lr: 0.001
  detector_lr: 0.004
  weight_decay: 0.0001
  betas:
  - 0.9
  - 0.999
  schedule: cosine
  warmup_fraction: 0.03
  min_lr_ratio: 0.01
  epochs: 40
  grad_clip: 5.0
  max_nonfinite: 20
  pose_every: 4
loss:
  t_weight: 1.0
  q_weight: 1.0
  rotation: cosine
  beta: 0.01
  detector_weight: 1.0
  keypoint_weight: 1.0
  mask_weight: 3.0
runtime:
  device: auto
  amp: true
  channels_last: true
  minutes: 15.0
  fit_to_minutes: true
  max_steps: null
  checkpoint_every: 100
  log_every: 10
  val_every: 1
  threads: 1
