"""The edge detector: edge targets and their decoding, its outputs and confidence, its
loss, and that a tiny one fits a few images."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from satpose.model import create_detector
from satpose.model.detector import boxes_to_normalized
from satpose.model.edge_detector import (
    CONFIDENCE_RADIUS,
    cell_centres,
    decode_edges,
    edge_confidence,
    edge_probabilities,
    expected_edges,
)
from satpose.training.losses import detector_output_loss, edge_detector_loss

TINY = {
    "name": "edge_detector",
    "backbone": "mobilenetv3_small_050",
    "levels": (1, 2, 3, 4),
    "channels": 16,
    "input_size": (64, 96),
}


def _gaussian_logits(edges_n: np.ndarray, n: int, sigma_cells: float = 1.0) -> torch.Tensor:
    """Logits ``(B, 2, n)`` whose softmax is a Gaussian of ``sigma_cells`` cells about
    each normalised edge ``edges_n (B, 2)``: the edge detector's training target."""
    c = cell_centres(n).double().numpy()
    z = -((c[None, None] - edges_n[..., None]) ** 2) / (2.0 * (sigma_cells / n) ** 2)
    return torch.from_numpy(z).float()


@pytest.mark.parametrize("size", [(40, 64), (37, 61)])
def test_edge_targets_decode_back_to_the_box_within_half_a_pixel(size):
    """Pixel boxes -> normalised -> Gaussian edge targets -> expected edges -> pixels
    again, on input sizes that are and are not multiples of the cell count."""
    h, w = size
    rng = np.random.default_rng(0)
    x0, y0 = rng.uniform(4.0, 0.4 * w, 50), rng.uniform(4.0, 0.4 * h, 50)
    x1, y1 = x0 + rng.uniform(3, 0.5 * w, 50), y0 + rng.uniform(3, 0.5 * h, 50)
    boxes = np.stack([x0, y0, x1, y1], 1)
    boxes = np.minimum(boxes, [w - 5, h - 5, w - 5, h - 5])  # edges 4+ px inside
    nb = boxes_to_normalized(boxes, w, h)
    lx = _gaussian_logits(nb[:, [0, 2]], w)
    ly = _gaussian_logits(nb[:, [1, 3]], h)
    out = decode_edges(lx, ly).double().numpy()
    back = out[:, :4] * np.array([w, h, w, h]) - 0.5
    assert np.abs(back - boxes).max() < 0.5
    assert out[:, 4].min() > 0.9  # a one-cell Gaussian is a confident answer


def test_outputs_by_mode_and_the_confidence():
    det = create_detector(TINY)
    x = torch.rand(3, 1, *TINY["input_size"])
    lx, ly = det.train()(x)
    assert lx.shape == (3, 2, 24) and ly.shape == (3, 2, 16)
    out = det.eval()(x)
    assert out.shape == (3, 5)
    box, conf = out[:, :4], out[:, 4]
    assert (box[:, 2:] >= box[:, :2]).all() and box.min() >= 0 and box.max() <= 1
    # a fresh detector's head is zero: uniform distributions, a low confidence
    near = np.abs(np.arange(24) + 0.5 - 12.0) <= CONFIDENCE_RADIUS  # about the centre
    np.testing.assert_allclose(conf.detach().numpy(), near.mean(), atol=1e-6)
    # a peaked distribution is confident, a two-peaked one is not
    p = torch.full((2, 2, 24), 1e-6)
    p[0, :, 5] = 1.0
    p[1, :, 5] = p[1, :, 18] = 0.5
    p = p / p.sum(-1, keepdim=True)
    q = p.clone()[:, :, :16] / p[:, :, :16].sum(-1, keepdim=True)
    c = edge_confidence(p, q, expected_edges(p, q))
    assert c[0] > 0.99 and c[1] < 0.05


def test_loss_is_least_at_the_target_and_dispatches_on_the_output():
    gt = torch.tensor([[0.2, 0.3, 0.6, 0.7]])
    nb = gt.double().numpy()
    lx, ly = _gaussian_logits(nb[:, [0, 2]], 32), _gaussian_logits(nb[:, [1, 3]], 20)
    at_target = float(edge_detector_loss(lx, ly, gt))
    assert at_target < 1e-3
    shifted = float(edge_detector_loss(lx.roll(2, -1), ly, gt))
    assert shifted > at_target + 0.05
    assert float(detector_output_loss((lx, ly), gt)) == pytest.approx(at_target)
    # expected edges: the mean of the distributions
    px, py = edge_probabilities(lx, ly)
    np.testing.assert_allclose(expected_edges(px, py).numpy(), gt.numpy(), atol=2e-3)


def _scenes(n: int, hw: tuple[int, int], seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` dark noisy images with one bright rectangle each and their normalised
    boxes (the rectangle's outer pixel edges)."""
    h, w = hw
    rng = np.random.default_rng(seed)
    imgs = rng.normal(0.05, 0.02, (n, 1, h, w)).clip(0, 1).astype(np.float32)
    boxes = []
    for i in range(n):
        bw, bh = rng.integers(12, w // 2), rng.integers(10, h // 2)
        c0, r0 = rng.integers(2, w - bw - 2), rng.integers(2, h - bh - 2)
        imgs[i, 0, r0 : r0 + bh, c0 : c0 + bw] = rng.uniform(0.5, 1.0)
        boxes.append([c0 - 0.5, r0 - 0.5, c0 + bw - 0.5, r0 + bh - 0.5])
    return torch.from_numpy(imgs), torch.from_numpy(boxes_to_normalized(np.array(boxes), w, h))


def test_a_tiny_edge_detector_fits_twenty_images():
    from satpose.metrics import bbox_iou

    torch.manual_seed(0)
    det = create_detector(TINY)
    x, gt = _scenes(20, TINY["input_size"], seed=1)
    opt = torch.optim.AdamW(det.parameters(), 3e-3)
    det.train()
    for step in range(300):
        for g in opt.param_groups:
            g["lr"] = 3e-3 * min(1.0, (step + 1) / 20) * (0.05 + 0.95 * (1 - step / 300))
        loss = detector_output_loss(det(x), gt.float())
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        out = det.eval()(x).double().numpy()
    iou = bbox_iou(out[:, :4], gt.numpy())
    assert iou.mean() > 0.95, iou


def test_the_mask_head_and_its_loss():
    from satpose.training.losses import mask_loss

    det = create_detector({**TINY, "mask_head": True, "input_gamma": 0.5})
    x = torch.rand(2, 1, *TINY["input_size"])
    lx, ly, m = det.train()(x)
    assert m.shape == (2, 16, 24) and lx.shape == (2, 2, 24)
    assert det.eval()(x).shape == (2, 5)  # the mask is not an inference output
    mask = torch.zeros(2, 1, 64, 96)
    mask[:, :, :32, :48] = 1.0  # the top-left quarter: 8 x 12 of the 16 x 24 cells
    right = torch.full((2, 16, 24), -20.0)
    right[:, :8, :12] = 20.0
    ok = torch.tensor([True, True])
    assert float(mask_loss(right, mask, ok)) < 1e-6
    assert float(mask_loss(-right, mask, ok)) > 5.0
    # an image without a mask does not count
    half = torch.stack([right[0], -right[1]])
    assert float(mask_loss(half, mask, torch.tensor([True, False]))) < 1e-6
    assert float(mask_loss(half, mask, torch.tensor([False, False]))) == 0.0
    gt = torch.tensor([[0.1, 0.1, 0.5, 0.5]] * 2)
    with_mask = detector_output_loss((lx, ly, m), gt, mask, ok)
    edges_only = detector_output_loss((lx, ly), gt)
    assert float(with_mask) > float(edges_only)
    # mask_weight scales the mask term alone
    tripled = detector_output_loss((lx, ly, m), gt, mask, ok, mask_weight=3.0)
    expected = float(edges_only) + 3.0 * (float(with_mask) - float(edges_only))
    assert float(tripled) == pytest.approx(expected, rel=1e-5)
