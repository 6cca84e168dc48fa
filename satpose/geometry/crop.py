"""Crop windows and resampling: the aspect-keeping window about a box, its exact affine
map to network-input pixels, and the crop and resize that feed the networks.

Pixel convention (see the conventions): pixel centres at integer coordinates, so
pixel ``i`` covers ``[i - 0.5, i + 0.5]``; a crop window is given by its continuous
edges in full-image pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CropTransform:
    """A crop window in full-image pixels and its map to network-input pixels.

    ``x0, y0`` are the continuous left/top edges of the window, ``width`` x
    ``height`` its size in full-image pixels, with ``width / height == out_w /
    out_h`` (the aspect ratio of the network input is kept, so the map is a
    uniform scale plus a shift). A full-image pixel ``(u, v)`` lands at crop
    pixel ``((u - x0) * s - 0.5, (v - y0) * s - 0.5)`` with ``s = out_w / width``.
    """

    x0: float
    y0: float
    width: float
    height: float
    out_w: int
    out_h: int

    @property
    def scale(self) -> float:
        """Crop pixels per full-image pixel."""
        return self.out_w / self.width

    @property
    def center(self) -> np.ndarray:
        """Window centre in full-image pixel coordinates."""
        return np.array([self.x0 + 0.5 * self.width - 0.5, self.y0 + 0.5 * self.height - 0.5])

    @property
    def matrix(self) -> np.ndarray:
        """2x3 affine map full-image pixel -> crop pixel."""
        s = self.scale
        return np.array([[s, 0.0, (0.5 - self.x0) * s - 0.5], [0.0, s, (0.5 - self.y0) * s - 0.5]])

    @property
    def inverse_matrix(self) -> np.ndarray:
        """2x3 affine map crop pixel -> full-image pixel."""
        s = self.scale
        return np.array(
            [[1 / s, 0.0, self.x0 + 0.5 / s - 0.5], [0.0, 1 / s, self.y0 + 0.5 / s - 0.5]]
        )

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        """Full-image pixels ``(..., 2)`` to crop pixels."""
        uv = np.asarray(uv, dtype=np.float64)
        return (uv + 0.5 - np.array([self.x0, self.y0])) * self.scale - 0.5

    def to_full(self, uv: np.ndarray) -> np.ndarray:
        """Crop pixels ``(..., 2)`` to full-image pixels."""
        uv = np.asarray(uv, dtype=np.float64)
        return (uv + 0.5) / self.scale + np.array([self.x0, self.y0]) - 0.5

    def as_array(self) -> np.ndarray:
        """(x0, y0, width, height, out_w, out_h) as float64 (for batching)."""
        return np.array([self.x0, self.y0, self.width, self.height, self.out_w, self.out_h], float)

    @classmethod
    def from_array(cls, a: np.ndarray) -> CropTransform:
        a = np.asarray(a, dtype=np.float64)
        return cls(float(a[0]), float(a[1]), float(a[2]), float(a[3]), int(a[4]), int(a[5]))

    @classmethod
    def full_image(cls, width: int, height: int, out_w: int, out_h: int) -> CropTransform:
        """The smallest aspect-keeping window holding the whole image, centred."""
        return crop_window(
            np.array([-0.5, -0.5, width - 0.5, height - 0.5]), (out_w, out_h), scale=1.0
        )


#: The brief's second name for the same thing.
CropBox = CropTransform


def crop_window(
    box: np.ndarray,
    out_size: tuple[int, int],
    scale: float = 1.25,
    jitter: tuple[float, float] | None = None,
    rng: np.random.Generator | None = None,
) -> CropTransform:
    """The square-ish window about a box, with the network input's aspect ratio.

    ``box`` is (x_min, y_min, x_max, y_max) in full-image pixels, ``out_size`` the
    network input ``(width, height)``. The window is ``scale`` times the box's
    larger side (measured in the input's aspect) and centred on the box.
    ``jitter = (shift, zoom)`` moves the centre by up to ``shift`` window sizes and
    multiplies the size by a factor in ``[1/(1+zoom), 1+zoom]`` (log-uniform),
    drawn from ``rng``: the training-time stand-in for detector errors.
    """
    x_min, y_min, x_max, y_max = (float(v) for v in np.asarray(box, dtype=np.float64)[:4])
    out_w, out_h = int(out_size[0]), int(out_size[1])
    aspect = out_w / out_h
    bw, bh = max(x_max - x_min, 1.0), max(y_max - y_min, 1.0)
    w = scale * max(bw, bh * aspect)
    cx, cy = 0.5 * (x_min + x_max), 0.5 * (y_min + y_max)
    if jitter is not None:
        rng = np.random.default_rng() if rng is None else rng
        shift, zoom = jitter
        w *= float(np.exp(rng.uniform(-np.log1p(zoom), np.log1p(zoom))))
        cx += float(rng.uniform(-shift, shift)) * w
        cy += float(rng.uniform(-shift, shift)) * w / aspect
    h = w / aspect
    # Centre (cx, cy) is a pixel coordinate; the window's continuous left edge is
    # half a width to the left of it, plus the half pixel of the convention.
    return CropTransform(cx + 0.5 - 0.5 * w, cy + 0.5 - 0.5 * h, w, h, out_w, out_h)


def _area_taps(x0: float, width: float, n_out: int, n_src: int) -> tuple[np.ndarray, np.ndarray]:
    """Source indices and weights ``(n_out, taps)`` of one axis of :func:`apply_crop`.

    Output pixel ``j`` averages the source, read as constant over each pixel, over a
    footprint of ``a = max(1, width / n_out)`` source pixels centred where
    :meth:`CropTransform.to_full` puts ``j``: each source pixel weighs the length of
    its overlap with the footprint, divided by ``a``. Outside the image counts as 0.
    """
    step = width / n_out
    a = max(1.0, step)
    c = x0 - 0.5 + (np.arange(n_out) + 0.5) * step
    lo, hi = c - 0.5 * a, c + 0.5 * a
    first = np.floor(lo + 0.5).astype(np.int64)
    idx = first[:, None] + np.arange(int(np.ceil(a)) + 1)[None]
    wts = np.minimum(hi[:, None], idx + 0.5) - np.maximum(lo[:, None], idx - 0.5)
    wts = np.clip(wts, 0.0, None) / a
    wts[(idx < 0) | (idx >= n_src)] = 0.0
    return np.clip(idx, 0, n_src - 1), wts.astype(np.float32)


def apply_crop(
    img: np.ndarray, crop: CropTransform, out_size: tuple[int, int] | None = None
) -> np.ndarray:
    """Cut ``crop`` out of ``img`` and resize it to ``(out_w, out_h)``; outside the
    image is padded with 0. The dtype is kept (uint8 is rounded).

    Each output pixel is the mean of the source over its footprint in the window
    (``max(1, 1 / crop.scale)`` source pixels wide; separable, see
    :func:`_area_taps`): OpenCV's INTER_AREA where the window shrinks, bilinear
    interpolation where it enlarges (a one-pixel footprint is the bilinear weight).

    Written by hand because the output has to be a continuous function of the
    window: the inference pipeline runs the same images through two backends whose
    boxes differ by float rounding (about 1e-6), and a window that moves by 1e-6
    pixels must change the crop by as little. OpenCV's resize / warpAffine offer
    either a prefilter by an integer factor (``floor(1 / scale)``) on an integer
    grid (``floor(x0)``), both of which jump when the window crosses a threshold,
    or no prefilter at all (aliasing). The footprint weights here vary continuously
    with the window's edges and size.
    """
    out_w, out_h = (crop.out_w, crop.out_h) if out_size is None else out_size
    img = np.asarray(img)
    h, w = img.shape[:2]
    ix, wx = _area_taps(crop.x0, crop.width, out_w, w)
    iy, wy = _area_taps(crop.y0, crop.height, out_h, h)
    r0, r1 = int(iy.min()), int(iy.max()) + 1
    rows = img[r0:r1].astype(np.float32)
    tmp = np.einsum("rjk,jk->rj", rows[:, ix], wx)  # (rows, out_w)
    out = np.einsum("ik,ikj->ij", wy, tmp[iy - r0])  # (out_h, out_w)
    if img.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(np.float32)


def crop_box(box: np.ndarray, crop: CropTransform) -> np.ndarray:
    """A full-image box (x_min, y_min, x_max, y_max) in crop pixels."""
    b = np.asarray(box, dtype=np.float64)
    return np.concatenate([crop.to_crop(b[..., :2]), crop.to_crop(b[..., 2:])], axis=-1)


def detector_input(img: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """Full float image ``(H, W)`` resized (OpenCV INTER_AREA) to the detector's
    ``(h, w)``. The ratio depends on the image and input sizes alone, never on a
    box, so every backend resizes an image the same way. Normalised boxes are
    relative to the image edges, so they carry over to the full image whatever the
    ratio."""
    h, w = input_size
    return cv2.resize(np.asarray(img, dtype=np.float32), (w, h), interpolation=cv2.INTER_AREA)
