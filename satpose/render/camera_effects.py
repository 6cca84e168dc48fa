"""Camera effects on the linear render: stars, exposure, glare and bloom, the
paper's Gaussian blur (sigma 1 px at 1920x1200) and white noise (variance 0.0022
on the [0, 1] scale), then 8-bit quantisation."""

from __future__ import annotations

import numpy as np

from satpose.geometry import Camera
from satpose.render.scene import SceneParams

FULL_WIDTH = 1920  # the paper's blur sigma is in pixels of a 1920-wide image
STARS_PER_FULL_FRAME = 45.0


def add_stars(img: np.ndarray, sky: np.ndarray, rng: np.random.Generator) -> None:
    """Splat a sparse star field (in place) on pixels where ``sky`` is True.

    Star count is Poisson with a mean of :data:`STARS_PER_FULL_FRAME` per
    1920x1200 frame (scaled by area); brightness follows a steep power law, so most
    stars are faint and a few are bright; positions are sub-pixel (bilinear splat).
    """
    h, w = img.shape
    n = rng.poisson(STARS_PER_FULL_FRAME * (w * h) / (FULL_WIDTH * 1200))
    if n == 0:
        return
    x = rng.uniform(0, w - 1, n)
    y = rng.uniform(0, h - 1, n)
    b = 0.08 + 0.9 * rng.random(n) ** 4
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    star = np.zeros_like(img)
    for xi, yi, wt in (
        (x0, y0, (1 - fx) * (1 - fy)),
        (x1, y0, fx * (1 - fy)),
        (x0, y1, (1 - fx) * fy),
        (x1, y1, fx * fy),
    ):
        np.add.at(star, (yi, xi), (b * wt).astype(img.dtype))
    img += star * sky


def veiling_glare(shape: tuple[int, int], sun: np.ndarray, strength: float) -> np.ndarray:
    """A broad glow entering from the image side nearest the sun (or lamp)."""
    h, w = shape
    d = np.asarray(sun[:2], dtype=np.float64)
    d = d / (np.linalg.norm(d) + 1e-9)
    cx, cy = w / 2 + d[0] * 0.75 * w, h / 2 + d[1] * 0.75 * h
    s2 = 2 * (0.45 * w) ** 2
    # the Gaussian is separable: an outer product instead of a full-image exp
    gx = np.exp(-((np.arange(w) - cx) ** 2) / s2).astype(np.float32)
    gy = np.exp(-((np.arange(h) - cy) ** 2) / s2).astype(np.float32)
    return np.float32(strength) * np.outer(gy, gx)


def apply_camera_effects(layers, scene: SceneParams, camera: Camera) -> np.ndarray:
    """8-bit image from the linear layers of :class:`~satpose.render.renderer.Renderer`.

    Order: stars on the empty sky, exposure, bloom of highlights, veiling glare,
    gamma, Gaussian blur (``look.blur_sigma`` px at 1920 wide, scaled with the
    width like a resized image), white noise of variance ``look.noise_var``,
    clip to [0, 1], round to 8 bits. All randomness comes from ``scene.seed``.
    """
    import cv2

    look = scene.look
    rng = np.random.default_rng(scene.seed)
    img = layers.radiance.astype(np.float32).copy()
    if look.stars and scene.earth is None:
        sky = (layers.coverage <= 0) & (layers.earth <= 0)
        add_stars(img, sky, rng)
    img *= scene.exposure
    scale = camera.width / FULL_WIDTH
    if look.bloom > 0:
        high = np.maximum(img - 0.75, 0.0)
        sigma = max(6.0 * scale, 1.0)
        img += look.bloom * cv2.GaussianBlur(high, (0, 0), sigma) * 4.0
    if scene.glare > 0:
        img += veiling_glare(img.shape, np.asarray(scene.sun), scene.glare)
    np.maximum(img, 0.0, out=img)
    if look.gamma != 1.0:
        img = np.power(img, look.gamma, dtype=np.float32)
    sigma = look.blur_sigma * scale
    if sigma >= 0.25:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    noise = rng.standard_normal(img.shape, dtype=np.float32)
    noise *= np.float32(np.sqrt(look.noise_var))
    img += noise
    img *= np.float32(255.0)
    np.rint(img, out=img)
    np.clip(img, 0, 255, out=img)
    return img.astype(np.uint8)


__all__ = ["add_stars", "apply_camera_effects", "veiling_glare"]
