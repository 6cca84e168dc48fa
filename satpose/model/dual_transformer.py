"""The dual-channel transformer pose network (paper IV.C, IV.D, Fig. 3).

EfficientNet backbone (timm, MBConv with squeeze-excitation, one input channel,
random initialisation) -> two feature levels of different stride, P_t and P_r ->
per channel: 1x1 convolution "dimension editor" to ``d_model``, flattening to a
token sequence, 2-D sinusoidal positional encoding (Eq. 2), a PyTorch
transformer encoder-decoder with learned query tokens, flattening of the
decoder output and fully connected layers. The translation channel regresses the
three numbers of :mod:`satpose.model.pose_param`, the orientation channel four
numbers normalised to a unit quaternion.

Orientation activation: the paper names a quaternion "SoftMax-like" activation.
We use ``q = x / ||x||``: like a softmax it maps any output to a normalised
distribution, here the squared components ``q_i^2 = x_i^2 / sum_j x_j^2`` (which
sum to one), and it is the map onto the unit sphere that keeps the sign freedom
q ~ -q, which the sign-invariant loss then ignores.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from satpose.model.backbone import feature_backbone
from satpose.model.config import PoseNetConfig
from satpose.model.registry import register_model


def sinusoidal_encoding_2d(h: int, w: int, d_model: int, device=None, dtype=None) -> torch.Tensor:
    """2-D sine/cosine positional encoding ``(h * w, d_model)`` (paper Eq. 2).

    Half of the channels encode the row, half the column, each with Eq. 2:
    ``PE(pos, 2i) = sin(pos / 10000^(2i/d))``, ``PE(pos, 2i+1) = cos(...)`` with
    ``d = d_model / 2``. Tokens are in row-major order (as ``flatten(2)`` gives).
    """
    if d_model % 4:
        raise ValueError("d_model must be divisible by 4 for the 2-D encoding")
    d = d_model // 2
    i = torch.arange(0, d, 2, device=device, dtype=torch.float32)
    inv = torch.exp(-math.log(10000.0) * i / d)  # 1 / 10000^(2i/d)

    def enc(n: int) -> torch.Tensor:
        pos = torch.arange(n, device=device, dtype=torch.float32)[:, None] * inv[None]
        pe = torch.zeros(n, d, device=device)
        pe[:, 0::2] = torch.sin(pos)
        pe[:, 1::2] = torch.cos(pos)
        return pe

    pe_row, pe_col = enc(h), enc(w)
    pe = torch.cat(
        [pe_row[:, None, :].expand(h, w, d), pe_col[None, :, :].expand(h, w, d)], dim=-1
    ).reshape(h * w, d_model)
    return pe if dtype is None else pe.to(dtype)


def quaternion_activation(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Unit quaternion ``x / ||x||`` (see the module docstring)."""
    return F.normalize(x, dim=-1, eps=eps)


class TransformerChannel(nn.Module):
    """One channel: dimension editor, tokens + PE, encoder-decoder, flatten, FC."""

    def __init__(self, in_channels: int, out_dim: int, cfg: PoseNetConfig) -> None:
        super().__init__()
        self.d_model = cfg.d_model
        self.editor = nn.Conv2d(in_channels, cfg.d_model, kernel_size=1)
        d, kw = cfg.d_model, dict(batch_first=True, norm_first=cfg.norm_first)
        enc = nn.TransformerEncoderLayer(d, cfg.nhead, cfg.dim_feedforward, cfg.dropout, **kw)
        dec = nn.TransformerDecoderLayer(d, cfg.nhead, cfg.dim_feedforward, cfg.dropout, **kw)
        # PyTorch's own layers; built by hand instead of nn.Transformer only to turn
        # off the nested-tensor fast path, which pre-norm layers cannot use.
        self.encoder = nn.TransformerEncoder(
            enc, cfg.num_encoder_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False
        )
        self.decoder = nn.TransformerDecoder(dec, cfg.num_decoder_layers, norm=nn.LayerNorm(d))
        self.queries = nn.Parameter(torch.randn(cfg.num_queries, cfg.d_model) * 0.02)
        self.head = nn.Sequential(
            nn.Flatten(1),
            nn.Linear(cfg.num_queries * cfg.d_model, cfg.head_hidden),
            nn.GELU(),
            nn.Dropout(cfg.head_dropout),
            nn.Linear(cfg.head_hidden, out_dim),
        )

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        p = self.editor(feat)  # (B, d, h, w)
        b, d, h, w = p.shape
        tokens = p.flatten(2).transpose(1, 2)  # (B, h*w, d), row-major
        tokens = tokens + sinusoidal_encoding_2d(h, w, d, p.device, tokens.dtype)[None]
        tgt = self.queries[None].expand(b, -1, -1).to(tokens.dtype)
        z = self.decoder(tgt, self.encoder(tokens))  # (B, num_queries, d)
        return self.head(z)


class DualChannelPoseNet(nn.Module):
    """Crop ``(B, in_chans, H, W)`` in [0, 1] -> ``{"t": (B, 3), "q": (B, 4)}`` and/or
    ``{"heatmaps": (B, K, h, w)}`` (K = ``cfg.keypoints.n_keypoints``), by ``cfg.heads``.

    ``t`` is :mod:`~satpose.model.pose_param`'s ``(du, dv, log_s)``, ``q`` the
    allocentric unit quaternion; decode with
    :func:`satpose.model.pose_param.decode_pose`. ``heatmaps`` are the keypoint
    head's logits at stride :attr:`heatmap_stride` of the crop; decode with
    :func:`satpose.model.heatmaps.decode_heatmaps`.
    """

    #: the submodules of each head (``cfg.heads``): a fine-tune may start from weights
    #: with other heads (:func:`satpose.model.weights.load_state_dict_checked`)
    HEAD_MODULES = {"transformer": ("translation", "orientation"), "keypoints": ("keypoint_head",)}

    def __init__(self, cfg: PoseNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        use_t = "transformer" in cfg.heads
        use_k = "keypoints" in cfg.heads
        levels = sorted(
            ({cfg.level_t, cfg.level_r} if use_t else set())
            | (set(cfg.keypoints.levels) if use_k else set())
        )
        self.backbone = feature_backbone(cfg.backbone, cfg.in_chans, levels, cfg.drop_path_rate)
        chans = dict(zip(levels, self.backbone.feature_info.channels(), strict=True))
        self.strides = dict(zip(levels, self.backbone.feature_info.reduction(), strict=True))
        self._pos = {lvl: i for i, lvl in enumerate(levels)}
        if use_t:
            self.translation = TransformerChannel(chans[cfg.level_t], 3, cfg)
            self.orientation = TransformerChannel(chans[cfg.level_r], 4, cfg)
        if use_k:
            from satpose.model.keypoint_head import KeypointHead

            kl = cfg.keypoints.levels
            self.keypoint_head = KeypointHead(
                [chans[lv] for lv in kl], cfg.keypoints.channels, cfg.keypoints.n_keypoints
            )
            self.heatmap_stride = int(self.strides[kl[0]])

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        # [0, 1] -> roughly zero-mean unit-range input for the randomly initialised net
        feats = self.backbone(x * 2.0 - 1.0)
        out: dict[str, torch.Tensor] = {}
        if "transformer" in self.cfg.heads:
            p_t = feats[self._pos[self.cfg.level_t]]
            p_r = feats[self._pos[self.cfg.level_r]]
            out["t"] = self.translation(p_t).float()
            out["q"] = quaternion_activation(self.orientation(p_r).float())
        if "keypoints" in self.cfg.heads:
            kf = [feats[self._pos[lv]] for lv in self.cfg.keypoints.levels]
            out["heatmaps"] = self.keypoint_head(kf).float()
        return out


@register_model("pose")
def dual_transformer(cfg: PoseNetConfig) -> DualChannelPoseNet:
    """The paper's dual-channel transformer."""
    return DualChannelPoseNet(cfg)
