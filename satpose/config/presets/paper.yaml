# GPU preset at the paper's scale: crops of 224 x 224 px, the EfficientNet input the
# paper describes (Sec. IV.D), and up to 12,000 training images, the size of SPEED's
# training set (Table I). The rest (batch, learning rate, schedule, epochs, mixed
# precision, the keypoint head, the detector) is satpose's choice: the paper gives none
# of it. Scale the batch and learning rate together for other GPU counts.
seed: 0
data:
  crop_scale: 1.25
  crop_jitter: 0.1
  batch_size: 48
  workers: 8
  val_fraction: 0.1
  max_train_images: 12000
  max_val_images: 1000
  augment:
    enabled: true
    blur_sigma: 1.0
    noise_var: 0.0022
    blur_noise_p: 0.5
    photometric_p: 0.5
model:
  pose:
    backbone: efficientnet_b0
    input_size: [224, 224]
    # the paper's dual-channel transformer, and satpose's keypoint head on the same
    # backbone (fused at inference; satpose's Table II prints a row per method)
    heads: [transformer, keypoints]
    keypoints:
      levels: [1, 2, 3, 4]
      channels: 96
      sigma: 6.0
      tta_turns: 4  # test-time quarter-turns of each crop (docs/model.md)
      retry_crop_scales: [1.1, 2.0]  # second crops where PnP finds no pose (docs/model.md)
      recrop: true  # and a second crop about each pose's own box (docs/model.md)
    level_t: 3
    level_r: 4
    d_model: 256
    nhead: 8
    num_encoder_layers: 2
    num_decoder_layers: 2
    dim_feedforward: 512
    dropout: 0.1
    num_queries: 4
    head_hidden: 512
    head_dropout: 0.1
  detector:  # no name: box_detector, the schema's default (the quick preset names edge_detector)
    backbone: tinynet_d
    input_size: [240, 384]
    channels: 64
    refine_passes: 1  # a second pass on a full-resolution window about the first box
    refine_train_fraction: 0.5  # half the detector's inputs are such windows
    tta_flips: true  # every pass also on its mirrored inputs (docs/model.md)
optim:
  lr: 5.0e-4
  weight_decay: 1.0e-2
  schedule: cosine
  warmup_fraction: 0.02
  epochs: 60
  grad_clip: 5.0
runtime:
  device: cuda
  amp: true
  checkpoint_every: 500
  log_every: 50
