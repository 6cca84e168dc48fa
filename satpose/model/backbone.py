"""The timm feature backbone every network of satpose is built on (paper IV.D)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


def feature_backbone(
    name: str, in_chans: int, levels: Sequence[int], drop_path_rate: float = 0.0
) -> nn.Module:
    """timm's ``features_only`` model ``name``, randomly initialised, returning the
    feature maps of ``levels`` (for EfficientNet 0..4 are strides 2, 4, 8, 16, 32);
    ``.feature_info`` gives their channels and strides."""
    import timm

    return timm.create_model(
        name,
        pretrained=False,
        features_only=True,
        in_chans=in_chans,
        out_indices=tuple(levels),
        drop_path_rate=drop_path_rate,
    )


def memory_format(channels_last: bool) -> torch.memory_format:
    """The memory order to put a network in (``module.to(memory_format=...)``):
    channels-last (NHWC) makes these depthwise-heavy networks markedly faster on a
    CPU (``bench/bench_model.py --preset quick``) and is what AMP on a GPU wants; the
    outputs are the same up to float rounding."""
    return torch.channels_last if channels_last else torch.preserve_format
