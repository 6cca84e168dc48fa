"""Cutting training inputs from cached windows: pure pixel geometry.

A cached level is an image and the full-image :class:`CropTransform` it holds
(``win``: a window about the box; ``mid``: the whole image at a lower scale;
:class:`CacheParams` their sizes, from the training config). A full-image crop
``C`` lies in level ``W``'s pixels as :func:`in_window` ``(C, W)``;
:func:`cut` takes a crop, or a crop of the image warped by an in-plane rotation's
pixel map, from the finest level that holds it. :func:`mask_runs` /
:func:`rotated_box`: a mask kept as its runs of pixels per row, and the box of the
mask after a rotation, without the mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from satpose.config import TrainConfig
from satpose.geometry import CropTransform, apply_crop, crop_window

RUNS = 4  # runs of mask pixels kept per row (rendered Tango masks have up to 3)
Level = tuple[np.ndarray, CropTransform]  # an image and the full-image window it holds


@dataclass(frozen=True)
class CacheParams:
    """What a cache's arrays hold; part of its key."""

    image_wh: tuple[int, int]
    det_hw: tuple[int, int]
    window_scale: float
    window_px: int
    mid_wh: tuple[int, int]
    masks: bool

    def box_window(self, box: np.ndarray) -> CropTransform:
        """The ``win`` window about ``box``: ``window_scale`` times its larger side, at
        least ``window_px`` image pixels (then on the pixel grid: a plain copy)."""
        p = self.window_px
        w = crop_window(box, (p, p), scale=self.window_scale)
        if w.width >= p:
            return w
        x0, y0 = round(w.x0 + 0.5 * (w.width - p)), round(w.y0 + 0.5 * (w.height - p))
        return CropTransform(float(x0), float(y0), p, p, p, p)

    def mid_window(self) -> CropTransform:
        """The whole image's window at the ``mid`` level."""
        return CropTransform.full_image(*self.image_wh, *self.mid_wh)


def cache_params(cfg: TrainConfig, image_wh: tuple[int, int], masks: bool = False) -> CacheParams:
    """Levels for ``cfg``'s crops and detector. ``win`` holds every pose crop, also
    after an in-plane rotation: a crop reaches ``hs = crop_scale (1 + 2 j)(0.5 + j)``
    box sides from the box centre (``j`` the jitter), up to sqrt(2) times more about
    a rotated box, and its preimage sqrt(2) times more again, hence ``4 hs``; its
    resolution is that of the most zoomed-in crop. ``mid`` is at the scale of a
    detector window as wide as ``win`` is at least."""
    d = cfg.data
    j = d.crop_jitter
    scale = max(3.0, 4.0 * d.crop_scale * (1 + 2 * j) * (0.5 + j))
    px_per_side = max(cfg.crop_wh) * (1 + 2 * j) / d.crop_scale
    px = 32 * math.ceil(scale * px_per_side / 32)
    det_h, det_w = (int(v) for v in cfg.model.detector.input_size)
    s = min(1.0, det_w / px)
    w, h = int(image_wh[0]), int(image_wh[1])
    mid = (max(1, round(w * s)), max(1, round(h * s)))
    return CacheParams((w, h), (det_h, det_w), float(scale), int(px), mid, bool(masks))


def in_window(crop: CropTransform, window: CropTransform) -> CropTransform:
    """Full-image crop ``crop`` in the pixels of a cached window ``window`` (edge
    coordinates scale about the window's edge): cutting it from the window's image
    gives the crop of the full image, to resampling error."""
    s = window.scale
    return CropTransform(
        (crop.x0 - window.x0) * s,
        (crop.y0 - window.y0) * s,
        crop.width * s,
        crop.height * s,
        crop.out_w,
        crop.out_h,
    )


def mask_runs(mask: np.ndarray | None, height: int) -> np.ndarray:
    """The runs of mask pixels in each image row: first and last column of up to
    :data:`RUNS` runs, ``(height, RUNS, 2)`` int16, -1 where there are fewer (all
    rows without a mask); a row with more has its narrowest gaps filled. A rotation's
    box comes from them (:func:`rotated_box`)."""
    runs = np.full((height, RUNS, 2), -1, np.int16)
    if mask is None:
        return runs
    edges = np.diff(np.pad(mask.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    for y in np.flatnonzero(mask.any(axis=1)):
        first, last = np.flatnonzero(edges[y] == 1), np.flatnonzero(edges[y] == -1) - 1
        while len(first) > RUNS:  # fill the narrowest gap
            g = int(np.argmin(first[1:] - last[:-1]))
            first, last = np.delete(first, g + 1), np.delete(last, g)
        runs[y, : len(first)] = np.stack([first, last], 1)
    return runs


def _affine3(m: np.ndarray) -> np.ndarray:
    return np.vstack([np.asarray(m, dtype=np.float64), [0.0, 0.0, 1.0]])


def _preimage(crop: CropTransform, inv: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest full-image pixel coordinates under the crop's outer edges,
    taken back through ``inv`` (2x3) when given."""
    ow, oh = crop.out_w - 0.5, crop.out_h - 0.5
    c = crop.to_full(np.array([[-0.5, -0.5], [ow, -0.5], [ow, oh], [-0.5, oh]]))
    if inv is not None:
        c = c @ inv[:, :2].T + inv[:, 2]
    return c.min(axis=0), c.max(axis=0)


def _holds(window: CropTransform, lo: np.ndarray, hi: np.ndarray) -> bool:
    edge_lo = np.array([window.x0, window.y0]) - 0.5
    edge_hi = edge_lo + np.array([window.width, window.height])
    return bool(np.all(lo >= edge_lo) and np.all(hi <= edge_hi))


def _clear_outside(out: np.ndarray, crop: CropTransform, frame: tuple[int, int]) -> None:
    """Zero the crop's pixels whose centres fall outside the ``(w, h)`` image frame."""
    x = crop.to_full(np.stack([np.arange(crop.out_w), np.zeros(crop.out_w)], 1))[:, 0]
    y = crop.to_full(np.stack([np.zeros(crop.out_h), np.arange(crop.out_h)], 1))[:, 1]
    out[:, (x < -0.5) | (x > frame[0] - 0.5)] = 0
    out[(y < -0.5) | (y > frame[1] - 0.5)] = 0


def cut(
    levels: list[Level],
    crop: CropTransform,
    rot: np.ndarray | None = None,
    frame: tuple[int, int] | None = None,
) -> np.ndarray:
    """Crop ``crop`` (full-image pixels) of the image, or of the image warped by the
    2x3 pixel map ``rot`` inside the ``frame = (w, h)``, from cached ``levels``
    (coarse to fine; the first holds the whole image); uint8 out."""
    inv = None if rot is None else cv2.invertAffineTransform(np.asarray(rot, np.float64))
    lo, hi = _preimage(crop, inv)
    img, win = levels[-1] if _holds(levels[-1][1], lo, hi) else levels[0]
    if inv is None:
        return apply_crop(img, in_window(crop, win))
    s = crop.scale
    if win.scale > 1.25 * s:  # warps alias when they shrink: shrink by area first
        m = 2.0 / s
        ow, oh = math.ceil((hi[0] - lo[0] + 2 * m) * s), math.ceil((hi[1] - lo[1] + 2 * m) * s)
        inter = CropTransform(lo[0] - m + 0.5, lo[1] - m + 0.5, ow / s, oh / s, ow, oh)
        img, win = apply_crop(img, in_window(inter, win)), inter
    to_src = _affine3(win.matrix) @ _affine3(inv) @ _affine3(crop.inverse_matrix)
    # cubic: at about 1:1 it blurs half as much as bilinear (against crops of the
    # rotated image, tests/training/test_window_cache.py)
    flags = cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP
    out = cv2.warpAffine(np.asarray(img), to_src[:2], (crop.out_w, crop.out_h), flags=flags)
    if frame is not None:
        _clear_outside(out, crop, frame)
    return out


def _clip_segments(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Segments ``p0 -> p1`` ``(n, 2)`` clipped to the box ``[lo, hi]`` (Liang-Barsky,
    vectorised): their clipped ends and whether anything is left of each."""
    d = p1 - p0
    t0, t1 = np.zeros(len(d)), np.ones(len(d))
    keep = np.ones(len(d), bool)
    for a in (0, 1):
        for p, q in ((-d[:, a], p0[:, a] - lo[a]), (d[:, a], hi[a] - p0[:, a])):
            flat = p == 0
            keep &= ~(flat & (q < 0))
            r = np.divide(q, p, out=np.zeros_like(q), where=~flat)
            t0 = np.where(~flat & (p < 0), np.maximum(t0, r), t0)
            t1 = np.where(~flat & (p > 0), np.minimum(t1, r), t1)
    keep &= t0 <= t1
    return p0 + t0[:, None] * d, p0 + t1[:, None] * d, keep


def rotated_box(runs: np.ndarray, rot: np.ndarray, frame: tuple[int, int]) -> np.ndarray | None:
    """Box (pixel edges) of a mask given by its runs of pixels per row ``(h, k, 2)``
    (:func:`mask_runs`) after the 2x3 pixel map ``rot``, within the ``(w, h)`` frame;
    None without mask pixels in the frame.

    Each run of pixel squares is mapped as its centre line plus the mapped half
    pixel: the box of the rotated mask to within a pixel, like
    :func:`satpose.data.augment.rotate_in_plane`'s (of a nearest-neighbour warp)."""
    y, k = np.nonzero(runs[:, :, 0] >= 0)
    if y.size == 0:
        return None
    a, b = rot[:, :2], rot[:, 2]
    p0 = np.stack([runs[y, k, 0] - 0.5, y], 1) @ a.T + b
    p1 = np.stack([runs[y, k, 1] + 0.5, y], 1) @ a.T + b
    half = 0.5 * np.abs(a[:, 1])  # the rows' half-pixel height, mapped
    lo, hi = np.array([-0.5, -0.5]), np.array([frame[0] - 0.5, frame[1] - 0.5])
    c0, c1, keep = _clip_segments(p0, p1, lo - half, hi + half)
    if not keep.any():
        return None
    ends = np.concatenate([c0[keep], c1[keep]])
    return np.concatenate([np.maximum(ends.min(0) - half, lo), np.minimum(ends.max(0) + half, hi)])


def whole_image(det: np.ndarray, rot: np.ndarray | None, frame: tuple[int, int]) -> np.ndarray:
    """The detector's whole-image input (cached ``det``), warped by the full-image
    pixel map ``rot`` carried over to its pixels."""
    det = np.asarray(det)
    if rot is None:
        return det
    dh, dw = det.shape
    sx, sy = dw / frame[0], dh / frame[1]
    s = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5]])
    m = _affine3(s) @ _affine3(rot) @ np.linalg.inv(_affine3(s))
    return cv2.warpAffine(det, m[:2], (dw, dh), flags=cv2.INTER_CUBIC, borderValue=0)
