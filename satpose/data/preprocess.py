"""Image preprocessing shared by training and inference (paper IV.B).

Pure numpy / OpenCV functions: 8-bit gray to float, the paper's blur and white
noise, background segmentation and histogram matching to a target domain. The
aspect-keeping crop and its affine map are :mod:`satpose.geometry.crop`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# --------------------------------------------------------------------------- intensity


def to_float(img_u8: np.ndarray) -> np.ndarray:
    """8-bit gray (or any integer/float image in 0..255) to float32 in [0, 1]."""
    img = np.asarray(img_u8)
    if img.dtype == np.uint8:
        return img.astype(np.float32) * np.float32(1.0 / 255.0)
    if img.dtype == np.uint16:
        return img.astype(np.float32) * np.float32(1.0 / 65535.0)
    return np.clip(img.astype(np.float32), 0.0, 1.0)


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Float image in [0, 1] to 8-bit (rounded, clipped); uint8 passes through."""
    img = np.asarray(img)
    if img.dtype == np.uint8:
        return img
    return np.clip(np.rint(img.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)


def gaussian_blur(img: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    """Gaussian blur with standard deviation ``sigma`` pixels (paper: sigma 1).

    The kernel spans +-3 sigma; the border is reflected. dtype is kept.
    """
    if sigma <= 0:
        return np.array(img, copy=True)
    k = 2 * int(np.ceil(3.0 * sigma)) + 1
    return cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)


def add_white_noise(
    img: np.ndarray, variance: float = 0.0022, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Zero-mean Gaussian white noise of ``variance`` (on the [0, 1] scale; paper:
    0.0022), clipped to [0, 1]. Takes and returns float32 (uint8 is converted)."""
    rng = np.random.default_rng() if rng is None else rng
    x = to_float(img)
    noise = rng.normal(0.0, np.sqrt(variance), size=x.shape).astype(np.float32)
    return np.clip(x + noise, 0.0, 1.0)


def synthetic_camera_effects(
    img: np.ndarray,
    rng: np.random.Generator,
    sigma: float = 1.0,
    variance: float = 0.0022,
) -> np.ndarray:
    """The paper's augmentation of synthetic images: blur (sigma 1) then white
    noise (variance 0.0022). Float32 [0, 1] out."""
    return add_white_noise(gaussian_blur(to_float(img), sigma), variance, rng)


# --------------------------------------------------------------------------- segmentation


def _best_component(fg: np.ndarray, energy: np.ndarray) -> np.ndarray:
    """The connected component of ``fg`` with the largest summed ``energy``."""
    n, lab = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(fg.shape, dtype=bool)
    score = np.bincount(lab.ravel(), weights=energy.ravel(), minlength=n)[1:]
    return lab == 1 + int(np.argmax(score))


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    m = mask.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = np.zeros_like(m)
    cv2.drawContours(out, contours, -1, 1, thickness=cv2.FILLED)
    return out.astype(bool)


def segment_spacecraft(
    img: np.ndarray, *, work_size: int = 480, k_intensity: float = 4.0, k_edge: float = 6.0
) -> np.ndarray:
    """Boolean foreground mask of the spacecraft against black space or the Earth.

    Classical, on a copy downscaled to ``work_size`` pixels on its long side and
    blurred (sigma 1):

    1. background estimate: a wide median of a 4x-downscaled copy (removes the
       spacecraft, keeps glare gradients and the large-scale Earth);
    2. foreground: pixels whose residual exceeds ``k_intensity`` robust noise
       sigmas (MAD), or whose gradient exceeds ``k_edge`` times the median
       gradient (the spacecraft's edges are sharp, the Earth's clouds are soft);
    3. closing and opening, then the connected component with the largest summed
       gradient (edge energy), with its holes filled; upscaled to the input size.

    Works well on black backgrounds; against the Earth it is a rough cue (the
    learned detector gives the crop; see docs/model.md for measured IoUs).
    """
    x = np.asarray(img)
    if x.ndim == 3:
        x = cv2.cvtColor(x, cv2.COLOR_BGR2GRAY)
    if x.dtype != np.uint8:
        x = to_uint8(to_float(x))
    h, w = x.shape
    f = min(1.0, work_size / max(h, w))
    sw, sh = max(8, round(w * f)), max(8, round(h * f))
    s = cv2.resize(x, (sw, sh), interpolation=cv2.INTER_AREA).astype(np.float32)
    s = cv2.GaussianBlur(s, (5, 5), 1.0)
    coarse = cv2.resize(s, (max(2, sw // 4), max(2, sh // 4)), interpolation=cv2.INTER_AREA)
    k = max(3, (min(coarse.shape) // 3) | 1)
    bg = cv2.medianBlur(np.clip(coarse, 0, 255).astype(np.uint8), min(k, 31)).astype(np.float32)
    bg = cv2.resize(bg, (sw, sh), interpolation=cv2.INTER_LINEAR)
    res = s - bg
    sigma = 1.4826 * float(np.median(np.abs(res - np.median(res)))) + 0.5
    g = cv2.magnitude(
        cv2.Sobel(s, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(s, cv2.CV_32F, 0, 1, ksize=3)
    )
    g_typ = 1.4826 * float(np.median(g)) + 0.5
    fg = (np.abs(res) > k_intensity * sigma) | (g > k_edge * g_typ)
    ker5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    ker3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_CLOSE, ker5, iterations=2)
    fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, ker3)
    m = _fill_holes(_best_component(fg, g))
    if f < 1.0:
        m = cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return m


# --------------------------------------------------------------------------- histograms


def histogram_match(img: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Match the gray-level histogram of ``img`` to ``reference`` (8-bit in and out)."""
    from skimage.exposure import match_histograms

    out = match_histograms(np.asarray(img), np.asarray(reference))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _cdf_u8(img: np.ndarray) -> np.ndarray:
    hist = np.bincount(np.asarray(img, dtype=np.uint8).ravel(), minlength=256).astype(np.float64)
    c = np.cumsum(hist)
    return c / c[-1]


@dataclass(frozen=True)
class HistogramMatcher:
    """Histogram matching to a target domain described by its mean CDF.

    Built once from a sample of target-domain images (``from_images``), then
    applied to every source image by a 256-entry lookup table: each gray level
    goes to the target level with the same cumulative frequency (the same rule as
    ``skimage.exposure.match_histograms``, with the reference CDF averaged over
    the sample instead of taken from one image).
    """

    target_cdf: tuple[float, ...]

    @classmethod
    def from_images(cls, images) -> HistogramMatcher:
        """Mean CDF of an iterable of 8-bit images."""
        cdfs = [_cdf_u8(im) for im in images]
        if not cdfs:
            raise ValueError("HistogramMatcher needs at least one target image")
        return cls(tuple(float(v) for v in np.mean(cdfs, axis=0)))

    def lut(self, img: np.ndarray) -> np.ndarray:
        """The 256-entry uint8 lookup table for this source image."""
        src = _cdf_u8(img)
        tgt = np.asarray(self.target_cdf)
        # interpolate over the levels the target actually uses (strictly rising CDF),
        # as skimage does over the template's unique values
        used = np.diff(np.concatenate([[0.0], tgt])) > 0
        levels = np.interp(src, tgt[used], np.arange(256, dtype=np.float64)[used])
        return np.clip(np.rint(levels), 0, 255).astype(np.uint8)

    def __call__(self, img: np.ndarray) -> np.ndarray:
        img = np.asarray(img)
        if img.dtype != np.uint8:
            img = to_uint8(img)
        return self.lut(img)[img]

    def to_dict(self) -> dict:
        return {"target_cdf": list(self.target_cdf)}

    @classmethod
    def from_dict(cls, d: dict) -> HistogramMatcher:
        cdf = np.asarray(d["target_cdf"], dtype=np.float64)
        if cdf.shape != (256,) or np.any(np.diff(cdf) < -1e-12):
            raise ValueError("target_cdf must be 256 non-decreasing values")
        return cls(tuple(float(v) for v in cdf))
