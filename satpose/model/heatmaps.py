"""Keypoint heatmaps in numpy: targets, and decoding to sub-pixel keypoints.

Written by hand because it is the contract between the network and PnP, and must
be the same code for the PyTorch and the ONNX Runtime paths (both hand their raw
logits to :func:`decode_heatmaps`; no torch here).

A heatmap is ``(K, h, w)`` logits at ``stride`` input pixels per cell; cell ``(i, j)``
has its centre at input pixel ``((j + 0.5) * stride - 0.5, (i + 0.5) * stride - 0.5)``
(pixel centres at integer coordinates). The network is trained so that
``softmax(logits)`` over the map is a Gaussian about the keypoint (DSNT-style:
expected coordinates plus a divergence to the Gaussian), so the logits are a
quadratic bowl near the keypoint: one Newton step on them (the Taylor refinement of
DARK) lands on its centre, exactly for a Gaussian.
"""

from __future__ import annotations

import numpy as np


def cell_centres(n: int, stride: float) -> np.ndarray:
    """Input-pixel coordinate of the centres of ``n`` heatmap cells along one axis."""
    return (np.arange(n, dtype=np.float64) + 0.5) * stride - 0.5


def gaussian_logits(uv: np.ndarray, shape: tuple[int, int], stride: float, sigma: float):
    """Log-probabilities ``(..., K, h, w)`` of normalised Gaussians (std ``sigma`` input
    pixels) about keypoints ``uv (..., K, 2)``: the training target's logits."""
    uv = np.asarray(uv, dtype=np.float64)
    h, w = shape
    xs, ys = cell_centres(w, stride), cell_centres(h, stride)
    dx = (xs - uv[..., 0:1]) ** 2  # (..., K, w)
    dy = (ys - uv[..., 1:2]) ** 2  # (..., K, h)
    logit = -(dy[..., :, None] + dx[..., None, :]) / (2.0 * sigma**2)
    m = logit.max(axis=(-1, -2), keepdims=True)
    return logit - m - np.log(np.exp(logit - m).sum(axis=(-1, -2), keepdims=True))


def softmax_maps(logits: np.ndarray) -> np.ndarray:
    """Softmax over each map's cells, ``(..., h, w)`` -> same shape, summing to 1."""
    z = np.asarray(logits, dtype=np.float64)
    z = z - z.max(axis=(-1, -2), keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=(-1, -2), keepdims=True)


def decode_heatmaps(
    logits: np.ndarray, stride: float, *, radius: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints ``(..., K, 2)`` in input pixels and confidences ``(..., K)`` in [0, 1].

    The peak is the arg-max cell; a Newton step on the logits over its 3x3
    neighbourhood refines it (kept within one cell of the peak, and skipped where the
    neighbourhood is flat or saddle-shaped, so that it cannot throw the peak off).
    The confidence is the softmax mass within ``radius`` cells of the peak: near 1
    for a sharp single peak, low for a spread or split one (a keypoint the network
    is unsure of, or a flip it cannot decide).
    """
    z = np.asarray(logits, dtype=np.float64)
    *lead, h, w = z.shape
    flat = z.reshape(-1, h, w)
    n = flat.shape[0]
    idx = flat.reshape(n, -1).argmax(axis=1)
    iy, ix = idx // w, idx % w
    # central differences on the logits about the peak cell, the 3x3 stencil moved
    # inside the map at its border (exact for a quadratic wherever it is centred)
    sy, sx = np.clip(iy, 1, max(h - 2, 1)), np.clip(ix, 1, max(w - 2, 1))
    yp, ym = np.minimum(sy + 1, h - 1), np.maximum(sy - 1, 0)
    xp, xm = np.minimum(sx + 1, w - 1), np.maximum(sx - 1, 0)
    r = np.arange(n)
    c = flat[r, sy, sx]
    gx = 0.5 * (flat[r, sy, xp] - flat[r, sy, xm])
    gy = 0.5 * (flat[r, yp, sx] - flat[r, ym, sx])
    hxx = flat[r, sy, xp] - 2 * c + flat[r, sy, xm]
    hyy = flat[r, yp, sx] - 2 * c + flat[r, ym, sx]
    hxy = 0.25 * (flat[r, yp, xp] - flat[r, yp, xm] - flat[r, ym, xp] + flat[r, ym, xm])
    det = hxx * hyy - hxy**2
    ok = (det > 1e-12) & (hxx < 0) & (hyy < 0)  # a maximum of a quadratic
    safe = np.where(ok, det, 1.0)
    px = np.where(ok, sx - (hyy * gx - hxy * gy) / safe, ix)
    py = np.where(ok, sy - (hxx * gy - hxy * gx) / safe, iy)
    px, py = np.clip(px, ix - 1.0, ix + 1.0), np.clip(py, iy - 1.0, iy + 1.0)
    u = (px + 0.5) * stride - 0.5
    v = (py + 0.5) * stride - 0.5
    p = softmax_maps(flat)
    yy, xx = np.arange(h)[None, :, None], np.arange(w)[None, None, :]
    near = (np.abs(yy - iy[:, None, None]) <= radius) & (np.abs(xx - ix[:, None, None]) <= radius)
    conf = (p * near).sum(axis=(1, 2))
    uv = np.stack([u, v], axis=-1).reshape(*lead, 2)
    return uv, conf.reshape(*lead)


__all__ = ["cell_centres", "decode_heatmaps", "gaussian_logits", "softmax_maps"]
