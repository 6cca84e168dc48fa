"""Training-config overrides that make the quick preset tiny enough for tests
(a few seconds per run on one CPU thread). Shared by the training, tuning and
export tests."""

TINY_TRAIN = {
    "model.pose.backbone": "tinynet_e",
    "model.pose.input_size": [48, 48],
    "model.pose.d_model": 16,
    "model.pose.nhead": 2,
    "model.pose.num_encoder_layers": 1,
    "model.pose.num_decoder_layers": 1,
    "model.pose.dim_feedforward": 32,
    "model.pose.head_hidden": 32,
    "model.pose.num_queries": 2,
    "model.detector.backbone": "tinynet_e",
    "model.detector.input_size": [48, 80],
    "model.detector.channels": 16,
    "data.batch_size": 2,
    "data.workers": 0,
    "data.augment.photometric_p": 0.0,
    "optim.epochs": 2,
    "runtime.device": "cpu",
    "runtime.minutes": None,
}
