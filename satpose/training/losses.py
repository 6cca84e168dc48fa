"""Training losses: pure functions on tensors, each returning a scalar tensor.

- rotation: invariant to q vs -q (``cosine``: 1 - |<q, q_gt>|; ``geodesic``: the
  angle 2 acos |<q, q_gt>| in radians, with the cosine clamped below 1 so the
  gradient stays finite at zero error);
- translation: smooth L1 on the crop-relative parameterisation of
  :mod:`satpose.model.pose_param`;
- detector: GIoU (torchvision) + L1 on normalised boxes;
- the joint loss of a training batch: pose + ``loss.detector_weight`` * detector.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from satpose.config import LossConfig

DEFAULT_WEIGHTS: dict[str, float] = {"t": 1.0, "q": 1.0}


def rotation_loss(
    q_pred: torch.Tensor, q_gt: torch.Tensor, kind: str = "cosine", eps: float = 1e-6
) -> torch.Tensor:
    """Mean sign-invariant rotation loss between quaternions ``(B, 4)``.

    Both inputs are normalised first. ``kind`` is ``"cosine"`` (1 - |<q, q_gt>|,
    in [0, 1]) or ``"geodesic"`` (radians, in [0, pi]).
    """
    dot = (F.normalize(q_pred.float(), dim=-1) * F.normalize(q_gt.float(), dim=-1)).sum(-1).abs()
    if kind == "cosine":
        return (1.0 - dot).mean()
    if kind == "geodesic":
        return (2.0 * torch.acos(dot.clamp(max=1.0 - eps))).mean()
    raise ValueError(f"unknown rotation loss {kind!r}")


def translation_loss(
    t_pred: torch.Tensor,
    t_gt: torch.Tensor,
    beta: float = 0.01,
    component_weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> torch.Tensor:
    """Smooth L1 on ``t_param (B, 3)`` = (du, dv, log_s), summed over components
    (with ``component_weights``) and averaged over the batch."""
    w = torch.as_tensor(component_weights, dtype=torch.float32, device=t_pred.device)
    per = F.smooth_l1_loss(t_pred.float(), t_gt.float(), beta=beta, reduction="none")
    return (per * w).sum(-1).mean()


def detector_loss(
    box_pred: torch.Tensor, box_gt: torch.Tensor, giou_weight: float = 1.0, l1_weight: float = 5.0
) -> torch.Tensor:
    """GIoU loss + weighted L1 between normalised boxes ``(B, 4)`` (x0, y0, x1, y1)."""
    from torchvision.ops import generalized_box_iou_loss

    p, g = box_pred.float(), box_gt.float()
    giou = generalized_box_iou_loss(p, g, reduction="mean")
    return giou_weight * giou + l1_weight * F.l1_loss(p, g)


def pose_loss(
    pred: Mapping[str, torch.Tensor],
    target: Mapping[str, torch.Tensor],
    weights: Mapping[str, float] | None = None,
    rotation_kind: str = "cosine",
    beta: float = 0.01,
) -> dict[str, torch.Tensor]:
    """Combined loss of the two channels.

    ``pred`` and ``target`` hold ``"t"`` (B, 3) and ``"q"`` (B, 4). Returns
    ``{"t": ..., "q": ..., "total": w_t * t + w_q * q}``.
    """
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    lt = translation_loss(pred["t"], target["t"], beta=beta)
    lq = rotation_loss(pred["q"], target["q"], kind=rotation_kind)
    return {"t": lt, "q": lq, "total": w["t"] * lt + w["q"] * lq}


def joint_loss(
    pred: Mapping[str, torch.Tensor],
    box_pred: torch.Tensor,
    target: Mapping[str, torch.Tensor],
    cfg: LossConfig,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The training loss of one batch: ``pose + cfg.detector_weight * detector``.

    ``pred`` is the pose network's output, ``box_pred`` the detector's normalised boxes;
    ``target`` holds ``"t"``, ``"q"`` and ``"det_box"``. Returns the total and the
    (detached) pose and detector terms.
    """
    weights = {"t": cfg.t_weight, "q": cfg.q_weight}
    lp = pose_loss(pred, target, weights, rotation_kind=cfg.rotation, beta=cfg.beta)["total"]
    ld = detector_loss(box_pred.float(), target["det_box"])
    return lp + cfg.detector_weight * ld, lp.detach(), ld.detach()
