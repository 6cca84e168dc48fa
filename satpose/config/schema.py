"""Training configuration: a pydantic model of every value a run depends on.

A run is fully described by its :class:`TrainConfig`, written to ``RUN/config.yaml``.
Presets (``quick``, ``paper``) are YAML files beside this module; a user file given
with ``--config`` is deep-merged over the preset, then ``--set key=value`` overrides
(the same dotted keys the tuner uses, :func:`apply_overrides`). Unknown keys are
errors that name the key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import contextlib
import copy
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from satpose.errors import SatposeError
from satpose.model.config import DetectorConfig, PoseNetConfig

PRESET_DIR = Path(__file__).parent / "presets"
PRESETS = ("quick", "paper")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class AugmentConfig(_Strict):
    """Augmentations of training crops (never applied to validation or test images).

    ``blur_sigma`` and ``noise_var`` are the paper's (IV.B.2): a Gaussian blur of
    sigma 1 and white noise of variance 0.0022 on [0, 1] images, each applied with
    probability ``blur_noise_p``."""

    enabled: bool = True
    blur_sigma: float = Field(1.0, ge=0.0)
    noise_var: float = Field(0.0022, ge=0.0)
    blur_noise_p: float = Field(0.5, ge=0.0, le=1.0)
    photometric_p: float = Field(0.5, ge=0.0, le=1.0)  # brightness/contrast, dropout, flare
    rotate_p: float = Field(0.0, ge=0.0, le=1.0)  # in-plane rotation, labels rotated too
    # the spacecraft composited over a background of data.backgrounds (by its mask)
    background_p: float = Field(0.0, ge=0.0, le=1.0)
    max_rotate_deg: float = Field(180.0, ge=0.0, le=180.0)
    # style randomisation: intensities through a random (often non-monotone) tone curve
    style_p: float = Field(0.0, ge=0.0, le=1.0)


class DataConfig(_Strict):
    """Inputs of both networks and how they are batched. The input sizes are the
    networks' own (``model.detector.input_size``, ``model.pose.input_size``)."""

    crop_scale: float = Field(1.25, ge=1.0, le=3.0)  # crop side / longest box side
    crop_jitter: float = Field(0.1, ge=0.0, le=0.5)  # training jitter of the true box
    batch_size: int = Field(16, ge=1)
    workers: int = Field(0, ge=0)
    train_split: str = "train"
    val_split: str | None = None  # None: the dataset's validation split, else a held-out part
    val_fraction: float = Field(0.1, gt=0.0, lt=1.0)
    max_train_images: int | None = Field(None, ge=1)  # the paper trains on 12,000
    max_val_images: int | None = Field(None, ge=1)
    hist_match_target: str | None = None  # a split name or image folder (target domain)
    # background images for data.augment.background_p (satpose render --backgrounds)
    backgrounds: str | None = None
    # a crop dataset's validation crops: another crop folder (None: val_fraction held out)
    val_data: str | None = None
    # hard-example mining on a crop dataset: the crops on which the starting weights put
    # fewer than mine_min_good keypoints within mine_max_px crop pixels, this many more
    # times in the training set (0: none)
    mine_copies: int = Field(0, ge=0)
    mine_max_px: float = Field(4.0, gt=0.0)
    mine_min_good: int = Field(6, ge=1)
    augment: AugmentConfig = AugmentConfig()

    @model_validator(mode="before")
    @classmethod
    def _retired_keys(cls, data: Any) -> Any:
        """Configs written before the decoded-window cache was retired carry
        ``cache: false``: accepted and dropped (``true`` is an error naming it)."""
        if isinstance(data, dict) and "cache" in data:
            data = dict(data)
            if data.pop("cache"):
                raise ValueError("data.cache was retired: remove the key")
        return data


class ModelConfig(_Strict):
    pose: PoseNetConfig = PoseNetConfig()
    detector: DetectorConfig = DetectorConfig()


class OptimConfig(_Strict):
    """AdamW over both networks, linear warm-up then cosine (or constant) decay;
    ``detector_lr``, ``backbone_lr``: the detector's and the pose network's backbone's
    own learning rates (None: ``lr``), on the same schedule; ``pose_every``: how often
    the pose network is trained."""

    lr: float = Field(1e-3, gt=0.0)
    detector_lr: float | None = Field(None, gt=0.0)
    # the pose network's backbone (all but its heads) at its own learning rate (None:
    # ``lr``), on the same schedule: heads that learn fast on features that move slowly,
    # e.g. the transformer trained end to end on keypoint-trained features
    backbone_lr: float | None = Field(None, gt=0.0)
    weight_decay: float = Field(1e-4, ge=0.0)
    betas: tuple[float, float] = (0.9, 0.999)
    schedule: Literal["cosine", "constant"] = "cosine"
    warmup_fraction: float = Field(0.05, ge=0.0, lt=1.0)
    min_lr_ratio: float = Field(0.01, ge=0.0, le=1.0)
    epochs: int = Field(10, ge=1)
    grad_clip: float | None = Field(5.0, gt=0.0)
    max_nonfinite: int = Field(20, ge=0)  # more skipped non-finite batches end the run
    # the pose network trains on every k-th step only (1: every step; 0: never, the
    # detector alone): the detector gets the rest of a fixed time budget; the logged
    # pose loss is the mean over all steps (0 on the steps without the pose network)
    pose_every: int = Field(1, ge=0)
    # the schedule's length in steps (None: ``epochs`` full passes); with it, as many
    # epochs run as the steps need
    steps: int | None = Field(None, ge=1)
    # parts kept as they are (no gradients, BatchNorm statistics kept): the pose
    # network's "backbone", its "transformer" or "keypoints" head, the "detector";
    # e.g. [backbone, keypoints]: the dual-channel transformer on trained features
    freeze: list[Literal["backbone", "transformer", "keypoints", "detector"]] = []
    # pose-network heads that start from random weights even where ``weights`` has
    # them, e.g. [transformer]: a transformer of another depth trained on a fine-tune's
    # features (what `satpose tune`'s transformer study does)
    reinit: list[Literal["transformer", "keypoints"]] = []


class LossConfig(_Strict):
    """Weights of :func:`satpose.training.losses.pose_loss` and the detector loss."""

    t_weight: float = Field(1.0, ge=0.0)
    q_weight: float = Field(1.0, ge=0.0)
    rotation: Literal["cosine", "geodesic"] = "cosine"
    beta: float = Field(0.01, gt=0.0)  # smooth-L1 knee of the translation loss
    detector_weight: float = Field(1.0, ge=0.0)
    keypoint_weight: float = Field(1.0, ge=0.0)  # the keypoint head's loss (when it has one)
    # the edge detector's mask-head loss, in the detector term (when it has a mask head)
    mask_weight: float = Field(1.0, ge=0.0)


class RuntimeConfig(_Strict):
    device: Literal["auto", "cpu", "cuda"] = "auto"
    amp: bool = True  # mixed precision; used on CUDA only
    # the networks in channels-last (NHWC) memory order, for training and inference: on
    # a CPU the quick preset's detector step took 0.79x the time of NCHW, detector +
    # pose 0.88x (bench/bench_model.py --preset quick), and its first epoch of
    # `satpose train` 0.84x; on a GPU it is the layout AMP wants
    channels_last: bool = True
    minutes: float | None = Field(None, gt=0.0)  # wall-time cap, stops cleanly
    # shorten the schedule (cosine end) to finish within `minutes`, from the measured
    # time per step; the fitted length is saved, so resuming stays exact
    fit_to_minutes: bool = False
    max_steps: int | None = Field(None, ge=1)  # stop after this many steps (checkpointed)
    checkpoint_every: int = Field(200, ge=1)  # steps
    log_every: int = Field(10, ge=1)  # steps
    val_every: int = Field(1, ge=1)  # epochs
    val_every_steps: int | None = Field(None, ge=1)  # also every this many steps
    # a fine-tune (``weights``) replaces the weights it started from only where a
    # one-sided paired t-test over the validation images gives a p-value at most this
    # (satpose.training.selection); 1.0: any gain of the validation mean
    fine_tune_p: float = Field(0.05, gt=0.0, le=1.0)
    threads: int | None = Field(None, ge=1)  # torch CPU threads (None: torch's default)


class TrainConfig(_Strict):
    """Everything a training run depends on."""

    seed: int = 0
    # a run folder or a shipped model's name (``satpose models``) whose best networks
    # training starts from instead of random weights (a fine-tune); None: random
    weights: str | None = None
    data: DataConfig = DataConfig()
    model: ModelConfig = ModelConfig()
    optim: OptimConfig = OptimConfig()
    loss: LossConfig = LossConfig()
    runtime: RuntimeConfig = RuntimeConfig()

    @property
    def detector_wh(self) -> tuple[int, int]:
        """(width, height) of the detector input (the downscaled whole image)."""
        h, w = self.model.detector.input_size
        return int(w), int(h)

    @property
    def crop_wh(self) -> tuple[int, int]:
        """(width, height) of the pose-network input crop."""
        h, w = self.model.pose.input_size
        return int(w), int(h)

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def format_errors(e: ValidationError, source: str, what: str = "config") -> str:
    """One line naming each bad key of a pydantic validation error."""
    parts = []
    for err in e.errors():
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
        parts.append(f"{key}: {msg}")
    return f"{source}: invalid {what} ({'; '.join(parts)})"


def validate_config(data: dict[str, Any], *, source: str = "config") -> TrainConfig:
    """A :class:`TrainConfig` from a plain dict; SatposeError naming each bad key."""
    if not isinstance(data, dict):
        raise SatposeError(f"{source}: a config must be a mapping, got {type(data).__name__}")
    try:
        return TrainConfig.model_validate(data)
    except ValidationError as e:
        raise SatposeError(format_errors(e, source)) from None


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into a copy of ``base``; nested mappings merge, other values replace."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_yaml(path: Path, what: str = "config") -> dict[str, Any]:
    """The mapping in YAML file ``path`` ({} when empty); SatposeError naming the
    file (and ``what`` it should hold) when it cannot be read or is no mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise SatposeError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise SatposeError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise SatposeError(f"{path}: a {what} must be a YAML mapping, got {type(data).__name__}")
    return data


def preset_dict(name: str) -> dict[str, Any]:
    if name not in PRESETS:
        raise SatposeError(f"unknown preset {name!r} (expected one of: {', '.join(PRESETS)})")
    return read_yaml(PRESET_DIR / f"{name}.yaml")


def load_preset(name: str) -> TrainConfig:
    """The ``quick`` or ``paper`` preset."""
    return validate_config(preset_dict(name), source=f"preset {name}")


def load_config(path: Path) -> TrainConfig:
    """A full config file (e.g. a run's ``config.yaml``)."""
    return validate_config(read_yaml(path), source=str(path))


def _set_dotted(d: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = d
    for i, p in enumerate(parts[:-1]):
        nxt = node.get(p)
        if not isinstance(nxt, dict):
            where = ".".join(parts[: i + 1])
            raise SatposeError(f"override {key!r}: {where!r} is not a config section")
        node = nxt
    if parts[-1] not in node:
        raise SatposeError(f"override {key!r}: unknown key")
    node[parts[-1]] = value


def apply_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> TrainConfig:
    """A new config with dotted-key values set, e.g. ``{"optim.lr": 1e-3,
    "model.pose.dropout": 0.1}``; unknown keys and invalid values raise SatposeError."""
    d = cfg.to_dict()
    for k, v in overrides.items():
        _set_dotted(d, k, v)
    return validate_config(d, source="overrides")


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["optim.lr=1e-3", "data.augment.enabled=false"]`` to a dict; values are YAML."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise SatposeError(f"--set {item!r}: expected KEY=VALUE")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise SatposeError(f"--set {item!r}: value is not valid YAML") from None
        if isinstance(value, str):  # YAML 1.1 reads "1e-3" as a string
            with contextlib.suppress(ValueError):
                value = float(value)
        out[key.strip()] = value
    return out


def resolve_config(
    preset: str = "quick",
    config_file: Path | None = None,
    overrides: dict[str, Any] | None = None,
    defaults: dict[str, Any] | None = None,
) -> TrainConfig:
    """Preset, then ``defaults`` (dotted keys that replace the preset's values but
    yield to the file's and the overrides', e.g. the sizes of the weights a fine-tune
    starts from), deep-merged with ``config_file``, then ``overrides`` (dotted keys)."""
    d = load_preset(preset).to_dict()  # every key, so that ``defaults`` can set any
    for k, v in (defaults or {}).items():
        _set_dotted(d, k, v)
    source = f"preset {preset}"
    if config_file is not None:
        d = deep_merge(d, read_yaml(config_file))
        source = str(config_file)
    cfg = validate_config(d, source=source)
    return apply_overrides(cfg, overrides) if overrides else cfg
