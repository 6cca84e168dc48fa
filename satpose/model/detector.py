"""The spacecraft detector: a light network on the downscaled full image that
returns the spacecraft's 2-D bounding box.

Design (written here because no library has a one-object box regressor that is
both light and accurate): a small timm EfficientNet-family backbone, two feature
levels fused FPN-style at the finer stride, and a dense head that predicts for
every cell a score and the distances (left, top, right, bottom) from the cell
centre to the box edges (as in FCOS). The box is the softmax(score)-weighted mean
of the per-cell boxes: one differentiable output, trained end to end with GIoU +
L1 (:func:`satpose.training.losses.detector_loss`), translation-equivariant, so
accurate to a fraction of a cell.

Box coordinates are normalised to the input: ``x_n = (u + 0.5) / W`` with ``u``
in pixels (pixel centres at integers), so (0, 0, 1, 1) is the whole image.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from satpose.geometry.crop import detector_input  # noqa: F401 - the one resize, re-exported
from satpose.model.backbone import feature_backbone
from satpose.model.config import DetectorConfig
from satpose.model.registry import register_model


def boxes_to_normalized(box_px, width: int, height: int):
    """Pixel boxes ``(..., 4)`` to normalised input coordinates (numpy or torch)."""
    scale = np.array([width, height, width, height], dtype=np.float64)
    if isinstance(box_px, torch.Tensor):
        return (box_px + 0.5) / torch.as_tensor(scale, dtype=box_px.dtype, device=box_px.device)
    return (np.asarray(box_px, dtype=np.float64) + 0.5) / scale


class ConvBNAct(nn.Sequential):
    def __init__(self, cin: int, cout: int, k: int = 3) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, k, padding=k // 2, bias=False), nn.BatchNorm2d(cout), nn.SiLU()
        )


class BoxDetector(nn.Module):
    """``(B, 1, h, w)`` in [0, 1] -> ``(B, 4)`` normalised (x_min, y_min, x_max, y_max)."""

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        if len(cfg.levels) != 2:
            raise ValueError(f"box_detector fuses two levels (finer, coarser), got {cfg.levels}")
        if cfg.input_gamma != 1.0 or cfg.mask_head:
            raise ValueError("box_detector has no input_gamma and no mask_head")
        self.cfg = cfg
        self.backbone = feature_backbone(cfg.backbone, cfg.in_chans, cfg.levels, cfg.drop_path_rate)
        c_fine, c_coarse = self.backbone.feature_info.channels()
        c = cfg.channels
        self.lat_fine = nn.Conv2d(c_fine, c, 1)
        self.lat_coarse = nn.Conv2d(c_coarse, c, 1)
        self.tower = nn.Sequential(ConvBNAct(c, c), ConvBNAct(c, c))
        self.score = nn.Conv2d(c, 1, 1)
        self.ltrb = nn.Conv2d(c, 4, 1)
        nn.init.zeros_(self.score.weight)
        nn.init.zeros_(self.score.bias)
        nn.init.constant_(self.ltrb.bias, -2.25)  # softplus -> 0.1: small initial boxes

    def dense(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-cell score logits ``(B, h*w)`` and boxes ``(B, h*w, 4)`` (normalised)."""
        f_fine, f_coarse = self.backbone(x * 2.0 - 1.0)
        y = self.lat_fine(f_fine) + F.interpolate(
            self.lat_coarse(f_coarse), size=f_fine.shape[-2:], mode="nearest"
        )
        y = self.tower(y)
        h, w = y.shape[-2:]
        logits = self.score(y).flatten(1).float()
        d = F.softplus(self.ltrb(y).float()).flatten(2).transpose(1, 2)  # (B, hw, 4)
        gy, gx = torch.meshgrid(
            (torch.arange(h, device=y.device, dtype=torch.float32) + 0.5) / h,
            (torch.arange(w, device=y.device, dtype=torch.float32) + 0.5) / w,
            indexing="ij",
        )
        cx, cy = gx.reshape(1, -1), gy.reshape(1, -1)
        boxes = torch.stack([cx - d[..., 0], cy - d[..., 1], cx + d[..., 2], cy + d[..., 3]], -1)
        return logits, boxes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The box ``(B, 4)``: the score-weighted mean of the per-cell boxes."""
        logits, boxes = self.dense(x)
        w = torch.softmax(logits, dim=1)
        return (w[..., None] * boxes).sum(1).clamp(0.0, 1.0)


@register_model("detector")
def box_detector(cfg: DetectorConfig) -> BoxDetector:
    """Dense FCOS-style single-box detector with a soft-voted output box."""
    return BoxDetector(cfg)
