"""Training losses: pure functions on tensors, each returning a scalar tensor.

- rotation: invariant to q vs -q (``cosine``: 1 - |<q, q_gt>|; ``geodesic``: the
  angle 2 acos |<q, q_gt>| in radians, with the cosine clamped below 1 so the
  gradient stays finite at zero error);
- translation: smooth L1 on the crop-relative parameterisation of
  :mod:`satpose.model.pose_param`;
- detector: GIoU (torchvision) + L1 on normalised boxes (``box_detector``); L1 on
  the expected edges plus the Jensen-Shannon divergence of each edge distribution to
  a Gaussian about the true edge (``edge_detector``);
- keypoints: DSNT-style, the L1 error of the heatmaps' expected coordinates plus the
  Jensen-Shannon divergence of each softmax heatmap to a Gaussian about the keypoint;
- the joint loss of a training batch: pose (+ ``loss.keypoint_weight`` * keypoints)
  + ``loss.detector_weight`` * detector.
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


def _js_to_gaussian(p: torch.Tensor, target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Jensen-Shannon divergence ``(B, E)`` of 1-D distributions ``p (B, E, n)`` over
    the normalised cell centres to Gaussians of std ``sigma`` about ``target (B, E)``."""
    from satpose.model.edge_detector import cell_centres

    c = cell_centres(p.shape[-1], p.device)
    g = torch.exp(-((c - target[..., None]) ** 2) / (2.0 * sigma**2))
    g = g / g.sum(-1, keepdim=True).clamp_min(1e-12)
    m, eps = 0.5 * (p + g), 1e-12
    kl_pm = (p * (torch.log(p + eps) - torch.log(m + eps))).sum(-1)
    kl_gm = (g * (torch.log(g + eps) - torch.log(m + eps))).sum(-1)
    return 0.5 * (kl_pm + kl_gm)


def edge_detector_loss(
    lx: torch.Tensor,
    ly: torch.Tensor,
    box_gt: torch.Tensor,
    sigma_cells: float = 1.0,
    l1_weight: float = 4.0,
) -> torch.Tensor:
    """The edge detector's loss (:mod:`satpose.model.edge_detector`) on its edge logits
    ``lx (B, 2, w)``, ``ly (B, 2, h)`` against normalised boxes ``(B, 4)``:
    ``l1_weight`` x the mean L1 error of the expected edges (normalised) plus the mean
    Jensen-Shannon divergence of each edge's distribution to a Gaussian of std
    ``sigma_cells`` cells about the true edge.

    Written here (after Nibali et al.'s DSNT) because no library has it: the L1 term
    is the sub-cell accuracy, the divergence keeps each distribution one peak and
    gives a gradient from random weights on.
    """
    from satpose.model.edge_detector import edge_probabilities, expected_edges

    g = box_gt.float()
    px, py = edge_probabilities(lx, ly)
    l1 = (expected_edges(px, py) - g).abs().mean()
    js = torch.cat(
        [
            _js_to_gaussian(px, g[:, [0, 2]], sigma_cells / px.shape[-1]),
            _js_to_gaussian(py, g[:, [1, 3]], sigma_cells / py.shape[-1]),
        ],
        1,
    ).mean()
    return l1_weight * l1 + js


def mask_loss(logits: torch.Tensor, mask: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of mask logits ``(B, h, w)`` against each cell's share of a
    mask ``(B, 1, H, W)`` (area-averaged to ``(h, w)``), over the ``valid (B,)``
    images (0 without any)."""
    target = F.adaptive_avg_pool2d(mask.float(), logits.shape[-2:])[:, 0]
    per = F.binary_cross_entropy_with_logits(logits.float(), target, reduction="none")
    v = valid.float()
    return (per.mean((1, 2)) * v).sum() / v.sum().clamp_min(1.0)


def detector_output_loss(
    out,
    box_gt: torch.Tensor,
    mask: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
    mask_weight: float = 1.0,
) -> torch.Tensor:
    """The detector's loss on its training-mode output: a box ``(B, 4)``
    (``box_detector``: :func:`detector_loss`) or edge logits ``(lx, ly)``
    (``edge_detector``: :func:`edge_detector_loss`), plus ``mask_weight`` x
    :func:`mask_loss` of its mask logits when it has a mask head
    (``(lx, ly, mask_logits)``) against ``mask``."""
    if isinstance(out, torch.Tensor):
        return detector_loss(out.float(), box_gt)
    loss = edge_detector_loss(out[0], out[1], box_gt)
    if len(out) > 2 and mask is not None:
        ok = valid if valid is not None else torch.ones(len(mask), device=mask.device)
        loss = loss + mask_weight * mask_loss(out[2], mask, ok)
    return loss


def _cell_centres(n: int, stride: int, device) -> torch.Tensor:
    # the same convention as satpose.model.heatmaps.cell_centres
    return (torch.arange(n, device=device, dtype=torch.float32) + 0.5) * stride - 0.5


def keypoint_loss(
    logits: torch.Tensor, kp: torch.Tensor, valid: torch.Tensor, stride: int, sigma: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """DSNT-style loss of keypoint heatmaps ``(B, K, h, w)`` (logits at ``stride`` crop
    pixels per cell) against keypoints ``kp (B, K, 2)`` in crop pixels, over the
    ``valid (B, K)`` ones: ``(mean L1 error of the expected coordinates in pixels,
    mean Jensen-Shannon divergence of softmax(logits) to a Gaussian of std sigma)``.

    Written here (after Nibali et al.'s DSNT) because no library has it: the expected
    coordinates make the loss sub-pixel and differentiable, and the divergence to a
    Gaussian keeps the heatmap a single peak; unlike a plain heatmap MSE, a flat
    output is no resting point, so it learns from random weights.
    """
    b, k, h, w = logits.shape
    p = torch.softmax(logits.float().flatten(2), dim=-1).view(b, k, h, w)
    xs, ys = _cell_centres(w, stride, logits.device), _cell_centres(h, stride, logits.device)
    ex = (p.sum(2) * xs).sum(-1)
    ey = (p.sum(3) * ys).sum(-1)
    kp = kp.float()
    l1 = (ex - kp[..., 0]).abs() + (ey - kp[..., 1]).abs()
    gx = torch.exp(-((xs - kp[..., 0:1]) ** 2) / (2.0 * sigma**2))  # (B, K, w)
    gy = torch.exp(-((ys - kp[..., 1:2]) ** 2) / (2.0 * sigma**2))  # (B, K, h)
    g = gy[..., :, None] * gx[..., None, :]
    g = g / g.sum((-1, -2), keepdim=True).clamp_min(1e-12)
    m = 0.5 * (p + g)
    eps = 1e-12
    kl_pm = (p * (torch.log(p + eps) - torch.log(m + eps))).sum((-1, -2))
    kl_gm = (g * (torch.log(g + eps) - torch.log(m + eps))).sum((-1, -2))
    v = valid.float()
    n = v.sum().clamp_min(1.0)
    return (l1 * v).sum() / n, (0.5 * (kl_pm + kl_gm) * v).sum() / n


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
    box_pred: torch.Tensor | None,
    target: Mapping[str, torch.Tensor],
    cfg: LossConfig,
    *,
    heatmap_stride: int = 4,
    keypoint_sigma: float = 4.0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The training loss of one batch: ``pose + cfg.detector_weight * detector``.

    ``pred`` is the pose network's output (``t`` and ``q`` from the transformer head,
    ``heatmaps`` from the keypoint head: whichever it has), ``box_pred`` the detector's
    training-mode output (:func:`detector_output_loss`; None: no detector term);
    ``target`` holds ``"t"``, ``"q"``, ``"det_box"`` and, for the keypoint head,
    ``"kp"`` (crop pixels) and ``"kp_valid"``. The pose term is the transformer's loss plus
    ``cfg.keypoint_weight`` times the keypoint loss (its L1 normalised by half the crop
    width). Returns the total and the (detached) pose and detector terms.
    """
    device = next(iter(target.values())).device
    lp = torch.zeros((), device=device)
    if "t" in pred:
        weights = {"t": cfg.t_weight, "q": cfg.q_weight}
        lp = pose_loss(pred, target, weights, rotation_kind=cfg.rotation, beta=cfg.beta)["total"]
    if "heatmaps" in pred:
        hm = pred["heatmaps"]
        half = 0.5 * hm.shape[-1] * heatmap_stride
        l1, js = keypoint_loss(hm, target["kp"], target["kp_valid"], heatmap_stride, keypoint_sigma)
        lp = lp + cfg.keypoint_weight * (l1 / half + js)
    if box_pred is None:  # the pose network alone (a crop dataset)
        return lp, lp.detach(), torch.zeros((), device=device)
    ld = detector_output_loss(
        box_pred,
        target["det_box"],
        target.get("det_mask"),
        target.get("det_mask_valid"),
        mask_weight=cfg.mask_weight,
    )
    return lp + cfg.detector_weight * ld, lp.detach(), ld.detach()
