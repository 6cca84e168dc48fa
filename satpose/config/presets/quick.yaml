# CPU preset: at most 15 minutes on 2 cores, at low resolution (128 px crops).
# The pose network has both heads on one backbone: the paper's dual-channel
# transformer, narrowed (d_model 64, one encoder and one decoder layer per channel),
# and the keypoint heatmap head for PnP; the two are fused at inference. One torch
# thread for the networks and one data-loader worker process use the two cores.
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
    photometric_p: 0.0  # a 15-minute run is far from over-fitting: fit first
    rotate_p: 0.0
    max_rotate_deg: 180.0
model:
  pose:
    # MobileNetV3-small: MBConv + squeeze-excitation like EfficientNet, about 4x faster
    # per image than tinynet_e on a CPU at this size; one backbone for both heads
    backbone: mobilenetv3_small_100
    input_size: [128, 128]
    heads: [transformer, keypoints]
    keypoints:
      levels: [1, 2, 3, 4]  # strides 4 to 32, fused down to stride 4 (32 x 32 heatmaps)
      channels: 64
      sigma: 4.0
      # at inference each crop also turned by quarter-turns, the heatmaps averaged:
      # on the shipped model 6.35 -> 4.55 deg median rotation error; with tta_flips
      # the whole pipeline takes about 2.3 times as long (docs/model.md)
      tta_turns: 4
      # an image on which PnP finds no pose is cropped again at 1.1x the box: on 300
      # images of seed 5151 PnP then found a pose on 259 against 240, 4.57 -> 4.16 deg
      retry_crop_scales: [1.1, 2.0]
      # then every image cropped again about its pose's own box (the keypoints
      # projected under it), the pose of lower reprojection error kept: on the same
      # 300 images 3.75 -> 3.27 deg, 1.30 -> 1.29 %, the same 7.7 % flips
      recrop: true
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
    # the edge detector: the box's edges as four 1-D distributions (docs/model.md), on
    # MobileNetV3-small, levels at strides 4-32 fused to stride 4, the whole image at
    # 256 x 160 (the spacecraft 10-150 px wide there); bench/bench_detector.py measured
    # it against the earlier box_detector (tinynet_e at 128 x 80) in this preset
    name: edge_detector
    backbone: mobilenetv3_small_100
    input_size: [160, 256]
    levels: [1, 2, 3, 4]
    channels: 48
    input_gamma: 0.5  # the square root of the image: shadowed faces off black sky
    mask_head: true  # also learns the mask (rendered data has one): learns faster
    # two refinement passes, each on a full-resolution window about the box before it:
    # on one trained detector the second added 0.011 median IoU (bench/bench_detector.py)
    refine_passes: 2
    refine_scale: 1.6  # that window: 1.6 x the first box's larger side
    refine_train_fraction: 0.5  # half the detector's inputs are such windows
    refine_train_fill: [0.45, 0.8]  # the object's share of a training window's side
    # flagged below: 92 % of images without a spacecraft, 9.5 % of test images after
    # the 15 minutes (bench/bench_detector.py)
    min_confidence: 0.1
    # at inference every pass also on its input mirrored left-right and top-bottom,
    # the boxes averaged: on the shipped model mean IoU 0.852 -> 0.868
    tta_flips: true
loss:
  mask_weight: 3.0  # the detector's mask head: 3x its loss learnt faster than 1x
optim:
  lr: 1.0e-3
  # the detector's own learning rate; on the detector alone (8 minutes, one thread)
  # 4e-3 reached mean IoU 0.74 where 2e-3 reached 0.70 (docs/model.md); 8e-3 as 4e-3
  detector_lr: 4.0e-3
  weight_decay: 1.0e-4
  # the pose network on every 4th step: from random weights 15 minutes leave its
  # attitude at chance anyway, and the detector gets 1.6x the steps (a fine-tune from a
  # shipped model, as in the demo, trains it on every step: --set optim.pose_every=1)
  pose_every: 4
  schedule: cosine
  warmup_fraction: 0.03
  epochs: 40  # an upper bound: the schedule is fitted to the 15 minutes (8 epochs ended in ~8 min on an idle 2-core machine)
  grad_clip: 5.0
runtime:
  device: auto
  amp: true
  minutes: 15
  fit_to_minutes: true
  threads: 1
  checkpoint_every: 100
  log_every: 10
