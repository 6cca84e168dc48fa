"""The keypoint head: heatmaps of the spacecraft's keypoints (Tango's 11 by default)
from the pose network's backbone features (the "HRNet + PnP" family of the paper's
Table II, and the approach of the SPEC2019 winners and SPNv2).

A light FPN-style decoder: a 1x1 lateral convolution per backbone level, top-down
nearest-neighbour upsampling and sums down to the finest level, two 3x3
convolutions, and one 1x1 convolution to one logit map per keypoint. The logits are
trained DSNT-style (:func:`satpose.training.losses.keypoint_loss`) so that their
softmax is a Gaussian about the keypoint, and decoded in numpy
(:func:`satpose.model.heatmaps.decode_heatmaps`) so that the PyTorch and the ONNX
paths share the decoding. Written here because timm has backbones, not this head.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn


class ConvBNAct(nn.Sequential):
    """3x3 convolution, BatchNorm, SiLU."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.SiLU()
        )


class KeypointHead(nn.Module):
    """Backbone features (finest level first) -> ``(B, K, h, w)`` logits at the finest
    level's stride."""

    def __init__(self, in_channels: Sequence[int], channels: int, num_keypoints: int) -> None:
        super().__init__()
        self.lateral = nn.ModuleList(nn.Conv2d(c, channels, 1) for c in in_channels)
        self.tower = nn.Sequential(ConvBNAct(channels, channels), ConvBNAct(channels, channels))
        self.out = nn.Conv2d(channels, num_keypoints, 1)

    def forward(self, feats: Sequence[torch.Tensor]) -> torch.Tensor:
        y = self.lateral[-1](feats[-1])
        for f, lat in zip(reversed(feats[:-1]), reversed(self.lateral[:-1]), strict=True):
            y = F.interpolate(y, size=f.shape[-2:], mode="nearest") + lat(f)
        return self.out(self.tower(y))


__all__ = ["KeypointHead"]
