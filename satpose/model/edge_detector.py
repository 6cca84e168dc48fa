"""The edge detector: the spacecraft's box as four 1-D distributions, one per edge.

Design (written here because no library has a light one-object box regressor that
learns this fast from random weights): a timm backbone (``features_only``), its
levels fused FPN-style (top-down nearest upsampling and sum) at the finest level's
stride, two 3x3 conv-BN-SiLU layers and a 1x1 convolution to four logit maps. Each
map is pooled across the other axis with logsumexp (left and right edges over rows,
giving logits over columns; top and bottom over columns, giving logits over rows),
softmax-normalised, and each edge is the expected coordinate of its distribution
(soft-argmax, as in DSNT): differentiable, sub-cell accurate, one box per image.
Trained with L1 on the edges plus the Jensen-Shannon divergence of each
distribution to a Gaussian about the true edge
(:func:`satpose.training.losses.edge_detector_loss`), which gives a gradient from
the first step, where a box regressor sits at a flat start.

The distributions also give the detection's confidence: the probability mass of
each within :data:`CONFIDENCE_RADIUS` cells of its expectation, the least of the
four: near 1 for a sharp, single-peaked answer, low for a spread-out one (no
spacecraft, or several candidates).

With ``mask_head`` a fifth map learns the spacecraft's mask (binary cross-entropy
against the mask's share of each cell): a dense signal beside the four edges, which
speeds up learning from random weights; it is not used at inference.

Outputs: in training mode the edge logits ``(lx (B, 2, w), ly (B, 2, h))`` (what the
loss needs), then the mask logits ``(B, h, w)`` with ``mask_head``; in eval mode
``(B, 5)``: the box normalised to the input's edges (``x_n = (u + 0.5) / W``, see
:func:`satpose.model.detector.boxes_to_normalized`) and the confidence.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from satpose.model.backbone import feature_backbone
from satpose.model.config import DetectorConfig
from satpose.model.detector import ConvBNAct
from satpose.model.registry import register_model

#: Half-width (in cells of the finest feature level) of the window about each edge's
#: expectation whose probability mass is that edge's confidence.
CONFIDENCE_RADIUS = 2.0


def cell_centres(n: int, device=None) -> torch.Tensor:
    """Normalised centres ``(j + 0.5) / n`` of ``n`` cells spanning an input axis."""
    return (torch.arange(n, device=device, dtype=torch.float32) + 0.5) / n


def edge_probabilities(lx: torch.Tensor, ly: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Softmax of the edge logits: ``px (B, 2, w)`` (left, right), ``py (B, 2, h)``
    (top, bottom)."""
    return torch.softmax(lx.float(), -1), torch.softmax(ly.float(), -1)


def expected_edges(px: torch.Tensor, py: torch.Tensor) -> torch.Tensor:
    """Edges ``(B, 4)`` = (x_min, y_min, x_max, y_max), normalised: the expectations
    of the four distributions (unsorted: x_max may come out below x_min)."""
    ex = (px * cell_centres(px.shape[-1], px.device)).sum(-1)
    ey = (py * cell_centres(py.shape[-1], py.device)).sum(-1)
    return torch.stack([ex[:, 0], ey[:, 0], ex[:, 1], ey[:, 1]], -1)


def edge_confidence(px: torch.Tensor, py: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """``(B,)``: the least, over the four edges, of the probability mass within
    :data:`CONFIDENCE_RADIUS` cells of the edge's expected position."""
    masses = []
    for p, cols in ((px, (0, 2)), (py, (1, 3))):
        n = p.shape[-1]
        c = cell_centres(n, p.device)
        near = (c[None, None] - edges[:, cols, None]).abs() <= CONFIDENCE_RADIUS / n
        masses.append((p * near).sum(-1))
    return torch.cat(masses, 1).min(1).values


def decode_edges(lx: torch.Tensor, ly: torch.Tensor) -> torch.Tensor:
    """Edge logits to ``(B, 5)``: the box (sorted, clipped to [0, 1]) and its
    confidence."""
    px, py = edge_probabilities(lx, ly)
    e = expected_edges(px, py)
    conf = edge_confidence(px, py, e)
    lo = torch.minimum(e[:, :2], e[:, 2:]).clamp(0.0, 1.0)
    hi = torch.maximum(e[:, :2], e[:, 2:]).clamp(0.0, 1.0)
    return torch.cat([lo, hi, conf[:, None]], 1)


class EdgeDetector(nn.Module):
    """``(B, 1, h, w)`` in [0, 1] -> edge logits (training) or ``(B, 5)`` box and
    confidence (eval); see the module docstring."""

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = feature_backbone(cfg.backbone, cfg.in_chans, cfg.levels, cfg.drop_path_rate)
        c = cfg.channels
        chans = self.backbone.feature_info.channels()
        self.lateral = nn.ModuleList(nn.Conv2d(ci, c, 1) for ci in chans)
        self.tower = nn.Sequential(ConvBNAct(c, c), ConvBNAct(c, c))
        self.head = nn.Conv2d(c, 5 if cfg.mask_head else 4, 1)
        # a zero head starts every distribution uniform (all four edges at the centre):
        # the divergence term of the loss pulls each to its side from the first step
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def maps(self, x: torch.Tensor) -> torch.Tensor:
        """The head's logit maps ``(B, 4 or 5, h, w)`` at the finest fused level: left,
        right, top and bottom edge, then (``mask_head``) the mask."""
        if self.cfg.input_gamma != 1.0:
            x = x.clamp_min(0.0) ** self.cfg.input_gamma
        feats = self.backbone(x * 2.0 - 1.0)
        y = self.lateral[-1](feats[-1])
        for f, lat in zip(reversed(feats[:-1]), reversed(self.lateral[:-1]), strict=True):
            y = F.interpolate(y, size=f.shape[-2:], mode="nearest") + lat(f)
        return self.head(self.tower(y)).float()

    def forward(self, x: torch.Tensor):
        m = self.maps(x)
        # lx (B, 2, w): left / right edge logits over columns; ly (B, 2, h): top /
        # bottom over rows
        lx, ly = torch.logsumexp(m[:, :2], dim=2), torch.logsumexp(m[:, 2:4], dim=3)
        if self.training:
            return (lx, ly, m[:, 4]) if self.cfg.mask_head else (lx, ly)
        return decode_edges(lx, ly)


@register_model("detector")
def edge_detector(cfg: DetectorConfig) -> EdgeDetector:
    """Box edges as four soft-argmax distributions, with a confidence."""
    return EdgeDetector(cfg)
