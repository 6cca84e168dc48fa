"""Configuration of the pose network and the detector (pydantic, validated).

Every architecture choice the tuner searches (dropout, depth, d_model, heads) is a
plain field here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class KeypointHeadConfig(BaseModel):
    """The keypoint head (:mod:`satpose.model.keypoint_head`) on the pose network's
    backbone: ``levels`` are the backbone levels it fuses (finest first; its heatmaps
    have the finest one's stride), ``sigma`` the std of the Gaussian it is trained
    to put about each keypoint, in crop pixels. At inference, ``tta_turns`` 2 or 4
    also runs each crop turned by half- or quarter-turns and averages the heatmaps
    turned back (:mod:`satpose.inference.tta`; 4 needs a square crop). An image on
    which PnP finds no pose is cropped again at each of ``retry_crop_scales`` (times
    the box, as ``data.crop_scale``) in turn, and the first PnP pose is kept; where
    there is still none, at each of ``retry_coarse_scales`` about the detector's coarse
    (pass-0) box, which on a new look often holds the thin parts that the refinement
    pass cut off (docs/model.md). With
    ``recrop`` every image is then cropped again about the box of its pose (the
    keypoints projected under it), and the second pass's PnP pose replaces the first
    where its reprojection error is lower (or the first pass found none).

    Decoding (:class:`satpose.inference.decode.KeypointSettings`, which documents them;
    written into an ONNX export too): PnP leaves out keypoints whose heatmap confidence
    is below ``min_confidence``, counts as inliers those within ``ransac_crop_px`` crop
    pixels, and needs ``min_inliers`` of them; the fused pose keeps the transformer's
    where PnP's position lies farther than ``max_t_disagreement`` times its range from
    the transformer's. The defaults are the values these had as code constants, so
    that run folders written before load as they were.

    ``n_keypoints`` is the number of heatmaps, one per keypoint of the spacecraft:
    ``satpose train`` sets it from the dataset's ``spacecraft.json`` (a config without
    it, every run written before: Tango's 11). ``min_inliers`` above the spacecraft's
    keypoint count means all of them."""

    model_config = ConfigDict(extra="forbid")

    levels: tuple[int, ...] = (1, 2, 3, 4)
    channels: int = Field(64, ge=8)
    sigma: float = Field(4.0, gt=0.0)
    tta_turns: Literal[1, 2, 4] = 1
    retry_crop_scales: tuple[float, ...] = ()
    retry_coarse_scales: tuple[float, ...] = ()
    recrop: bool = False
    min_confidence: float = Field(0.1, ge=0.0, le=1.0)
    ransac_crop_px: float = Field(4.0, gt=0.0)
    min_inliers: int = Field(6, ge=4, le=256)
    max_t_disagreement: float = Field(0.5, gt=0.0)
    n_keypoints: int = Field(11, ge=4, le=256)

    @model_validator(mode="after")
    def _check(self) -> KeypointHeadConfig:
        if not self.levels or list(self.levels) != sorted(set(self.levels)):
            raise ValueError("keypoint head levels must be increasing, e.g. [1, 2, 3, 4]")
        for key in ("retry_crop_scales", "retry_coarse_scales"):
            if any(not 0.5 <= s <= 4.0 for s in getattr(self, key)):
                raise ValueError(f"{key} must lie in [0.5, 4] (times the box)")
        return self


class PoseNetConfig(BaseModel):
    """The dual-channel transformer (paper IV.C, IV.D), and the keypoint head.

    ``level_t`` / ``level_r`` index the backbone's feature levels (timm
    ``features_only``; for EfficientNet 0..4 are strides 2, 4, 8, 16, 32): P_t feeds
    the translation channel, P_r the orientation channel, and they must differ.
    ``heads`` names what the network predicts: ``transformer`` (the paper's two
    channels: translation and attitude) and/or ``keypoints`` (heatmaps of the
    spacecraft's keypoints, ``keypoints.n_keypoints``, for PnP), both on one backbone.
    """

    model_config = ConfigDict(extra="forbid")

    name: str = "dual_transformer"
    heads: tuple[Literal["transformer", "keypoints"], ...] = ("transformer",)
    keypoints: KeypointHeadConfig = KeypointHeadConfig()
    backbone: str = "efficientnet_b0"
    in_chans: int = Field(1, ge=1)
    input_size: tuple[int, int] = (160, 160)  # (height, width) of the crop
    level_t: int = Field(3, ge=0)
    level_r: int = Field(4, ge=0)
    d_model: int = Field(128, ge=8)
    nhead: int = Field(4, ge=1)
    num_encoder_layers: int = Field(2, ge=1)
    num_decoder_layers: int = Field(2, ge=1)
    dim_feedforward: int = Field(256, ge=8)
    dropout: float = Field(0.1, ge=0.0, lt=1.0)
    num_queries: int = Field(4, ge=1)
    head_hidden: int = Field(256, ge=8)
    head_dropout: float = Field(0.1, ge=0.0, lt=1.0)
    norm_first: bool = True
    drop_path_rate: float = Field(0.0, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _check(self) -> PoseNetConfig:
        if not self.heads or len(set(self.heads)) != len(self.heads):
            raise ValueError("heads must name transformer and/or keypoints, each once")
        if self.level_t == self.level_r:
            raise ValueError("level_t and level_r must be different feature levels")
        if self.d_model % 4:
            raise ValueError(f"d_model {self.d_model} must be divisible by 4 (2-D encoding)")
        if self.d_model % self.nhead:
            raise ValueError(f"d_model {self.d_model} is not divisible by nhead {self.nhead}")
        if min(self.input_size) < 32:
            raise ValueError("input_size must be at least 32 x 32")
        if self.keypoints.tta_turns == 4 and self.input_size[0] != self.input_size[1]:
            raise ValueError("keypoints.tta_turns 4 (quarter-turns) needs a square input_size")
        return self


class DetectorConfig(BaseModel):
    """The spacecraft detector on the downscaled full image.

    ``name`` picks the network: ``edge_detector`` (the box's four edges as 1-D
    distributions, :mod:`satpose.model.edge_detector`) or ``box_detector`` (a dense
    FCOS-style head with a soft-voted box, :mod:`satpose.model.detector`; the default
    here, so that run folders that do not name one load as they were written).
    ``input_size`` is (height, width); ``levels`` are the backbone levels fused (finer
    first; ``box_detector`` takes exactly two), ``channels`` the width of the fused
    features. The ``edge_detector`` raises its input to the power ``input_gamma``
    first (0.5: the square root, which lifts the dark, shadowed faces off black sky);
    with ``mask_head`` it also learns the spacecraft's mask at its output stride (a
    dense training signal, where masks exist; unused at inference).

    Coarse-to-fine: after the pass on the downscaled whole image, ``refine_passes``
    more passes of the same network run on a full-resolution window about the last
    box, ``refine_scale`` times its larger side (the detector's aspect ratio). For
    this the detector is trained on such windows too: a fraction
    ``refine_train_fraction`` of its training inputs are windows about jittered true
    boxes in which the object fills ``refine_train_fill`` of the window's side.

    A detection whose confidence (the ``edge_detector``'s: the probability mass of
    each edge's distribution near its expected position, the least of the four) is
    below ``min_confidence`` is flagged (no spacecraft found, or an unreadable output).
    With ``tta_flips`` every pass also runs on its input mirrored left-right and
    top-bottom, and the boxes are averaged (:mod:`satpose.inference.tta`).
    """

    model_config = ConfigDict(extra="forbid")

    name: str = "box_detector"
    backbone: str = "tinynet_d"
    in_chans: int = Field(1, ge=1)
    input_size: tuple[int, int] = (160, 256)
    levels: tuple[int, ...] = (2, 3)
    channels: int = Field(64, ge=8)
    drop_path_rate: float = Field(0.0, ge=0.0, lt=1.0)
    refine_passes: int = Field(0, ge=0, le=4)
    refine_scale: float = Field(2.0, ge=1.0, le=8.0)
    refine_train_fraction: float = Field(0.0, ge=0.0, le=1.0)
    refine_train_fill: tuple[float, float] = (0.2, 0.7)
    min_confidence: float = Field(0.25, ge=0.0, le=1.0)
    tta_flips: bool = False
    input_gamma: float = Field(1.0, gt=0.0, le=1.0)
    mask_head: bool = False

    @model_validator(mode="before")
    @classmethod
    def _drop_head(cls, data: Any) -> Any:
        # Run folders written before the field was removed hold ``head: dense`` (the
        # only head there ever was) in config.yaml: accepted and ignored.
        if isinstance(data, dict) and data.get("head") == "dense":
            data = {k: v for k, v in data.items() if k != "head"}
        return data

    @model_validator(mode="after")
    def _check(self) -> DetectorConfig:
        lo, hi = self.refine_train_fill
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError("refine_train_fill must be (low, high) with 0 < low <= high <= 1")
        if not self.levels or list(self.levels) != sorted(set(self.levels)):
            raise ValueError("detector levels must be increasing (finer first), e.g. (2, 3)")
        if min(self.input_size) < 32:
            raise ValueError("input_size must be at least 32 x 32")
        return self
