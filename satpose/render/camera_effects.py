"""Camera effects on the linear render: stars, exposure, glare and bloom, the
paper's Gaussian blur (sigma 1 px at 1920x1200), vignetting, white noise (variance
0.0022 on the [0, 1] scale), 8-bit quantisation, then JPEG artefacts when a scene
asks for them.

Every step but the noise is local, and most of a frame is smooth sky, so the
effects run on three parts that add up to the full-frame result: the sky (a
uniform level, or the Earth at its reduced resolution, with the broad glare), the
difference the spacecraft makes in its window (plus the reach of the blur and
bloom), and the stars (each blurred splat is separable). Only the noise and the
quantisation touch every pixel.
"""

from __future__ import annotations

from functools import lru_cache
from statistics import NormalDist

import numpy as np

from satpose.geometry import Camera
from satpose.render.layers import RenderLayers, upsample
from satpose.render.scene import SceneParams

FULL_WIDTH = 1920  # the paper's blur sigma is in pixels of a 1920-wide image
STARS_PER_FULL_FRAME = 45.0
GLARE_SCALE = 8  # the glare (a Gaussian about half the image wide) is made at 1/8 resolution
BLOOM_SIGMA = 6.0  # px at 1920 wide


class EffectsWork:
    """Full-frame scratch arrays reused from one image to the next (a fresh large
    array costs its page faults every time)."""

    def __init__(self) -> None:
        self._arrays: dict[tuple, np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        key = (name, shape, np.dtype(dtype).str)
        if key not in self._arrays:
            self._arrays[key] = np.empty(shape, dtype=dtype)
        return self._arrays[key]

    def radius2(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) squared distance from the image centre over the half-diagonal's
        (0 at the centre, 1 at the corners), made once per shape."""
        key = ("radius2", shape, "<f4")
        if key not in self._arrays:
            h, w = shape
            x = ((np.arange(w) - (w - 1) / 2) ** 2).astype(np.float32)
            y = ((np.arange(h) - (h - 1) / 2) ** 2).astype(np.float32)
            self._arrays[key] = (np.add.outer(y, x) / np.float32(x[0] + y[0])).astype(np.float32)
        return self._arrays[key]


def _radius(sigma: float) -> int:
    """Half the size of cv2.GaussianBlur's float32 kernel for ``sigma``."""
    return (int(round(sigma * 8 + 1)) | 1) // 2


def _blur(x: np.ndarray, sigma: float) -> np.ndarray:
    import cv2

    return cv2.GaussianBlur(x, (0, 0), sigma)


def glare_field(
    xs: np.ndarray, ys: np.ndarray, size: tuple[int, int], sun: np.ndarray, strength: float
) -> np.ndarray:
    """Veiling glare, a broad glow entering from the image side nearest the sun (or
    lamp), at pixel columns ``xs`` and rows ``ys`` of a ``size`` (W, H) image."""
    w, h = size
    d = np.asarray(sun[:2], dtype=np.float64)
    d = d / (np.linalg.norm(d) + 1e-9)
    cx, cy = w / 2 + d[0] * 0.75 * w, h / 2 + d[1] * 0.75 * h
    s2 = 2 * (0.45 * w) ** 2
    # the Gaussian is separable: an outer product instead of a full-image exp
    gx = np.exp(-((np.asarray(xs) - cx) ** 2) / s2).astype(np.float32)
    gy = np.exp(-((np.asarray(ys) - cy) ** 2) / s2).astype(np.float32)
    return np.float32(strength) * np.outer(gy, gx)


def veiling_glare(shape: tuple[int, int], sun: np.ndarray, strength: float) -> np.ndarray:
    """The glare over a whole ``shape`` (H, W) image."""
    h, w = shape
    return glare_field(np.arange(w), np.arange(h), (w, h), sun, strength)


def _tone(x: np.ndarray, scene: SceneParams, glare, width: int, s: int = 1) -> np.ndarray:
    """Exposure, bloom, glare, gamma and blur of radiance ``x`` sampled every ``s``
    pixels of a ``width``-wide image (a new array)."""
    look = scene.look
    scale = width / FULL_WIDTH
    x = x * np.float32(scene.exposure)
    if look.bloom > 0:
        high = np.maximum(x - np.float32(0.75), np.float32(0.0))
        x += np.float32(look.bloom * 4.0) * _blur(high, max(BLOOM_SIGMA * scale, 1.0) / s)
    if glare is not None:
        x += glare
    np.maximum(x, 0.0, out=x)
    if look.gamma != 1.0:
        x = np.power(x, look.gamma, dtype=np.float32)
    if look.blur_sigma * scale >= 0.25:
        x = _blur(x, look.blur_sigma * scale / s)
    return x


def _reach(scene: SceneParams, width: int) -> int:
    """How far (px) one pixel's radiance spreads through bloom and blur."""
    look, scale = scene.look, width / FULL_WIDTH
    r = _radius(look.blur_sigma * scale) if look.blur_sigma * scale >= 0.25 else 0
    if look.bloom > 0:
        r += _radius(max(BLOOM_SIGMA * scale, 1.0))
    return r + 1


def _uniform(level: float, scene: SceneParams, width: int) -> float:
    """The effects of a uniform sky (no glare): a uniform level again."""
    return float(_tone(np.full((8, 8), level, np.float32), scene, None, width)[0, 0])


def _sky(layers: RenderLayers, scene: SceneParams, out: np.ndarray) -> None:
    """The effects of the sky alone, written to ``out`` (H, W)."""
    w, h = layers.size
    glare = scene.glare > 0
    if layers.sky is None and not glare:
        out.fill(_uniform(layers.sky_level, scene, w))
        return
    if layers.sky is not None:
        low, s = layers.sky, layers.sky_scale
    else:
        s = GLARE_SCALE
        low = np.full((-(-h // s), -(-w // s)), layers.sky_level, np.float32)
    g = None
    if glare:  # at the low-resolution pixel centres: u = (u' + 0.5) s - 0.5
        ys = (np.arange(low.shape[0]) + 0.5) * s - 0.5
        xs = (np.arange(low.shape[1]) + 0.5) * s - 0.5
        g = glare_field(xs, ys, (w, h), np.asarray(scene.sun), scene.glare)
    low = _tone(low, scene, g, w, s)
    if low.shape[1] * s == w and low.shape[0] * s == h and s > 1:  # straight into ``out``
        import cv2

        cv2.resize(low, (w, h), dst=out, interpolation=cv2.INTER_LINEAR)
    else:
        out[:] = upsample(low, s, (w, h))


def _sky_region(layers: RenderLayers, box: tuple[int, int, int, int]) -> np.ndarray:
    """Linear sky radiance in ``box`` (x0, y0, x1, y1), as :meth:`RenderLayers.sky_full`
    has it there."""
    x0, y0, x1, y1 = box
    if layers.sky is None:
        return np.full((y1 - y0, x1 - x0), layers.sky_level, np.float32)
    s, low = layers.sky_scale, layers.sky
    # a low-resolution margin of 2 px makes the enlarged part equal the full enlargement
    lx0, ly0 = max(x0 // s - 2, 0), max(y0 // s - 2, 0)
    lx1, ly1 = min(-(-x1 // s) + 2, low.shape[1]), min(-(-y1 // s) + 2, low.shape[0])
    part = upsample(low[ly0:ly1, lx0:lx1], s, ((lx1 - lx0) * s, (ly1 - ly0) * s))
    return part[y0 - ly0 * s : y1 - ly0 * s, x0 - lx0 * s : x1 - lx0 * s]


def _add_spacecraft(layers: RenderLayers, scene: SceneParams, img: np.ndarray) -> None:
    """Add (in place) what the spacecraft changes: the effects of the composited
    window minus those of the sky alone, over the window and the effects' reach."""
    if layers.window is None:
        return
    w, h = layers.size
    m = _reach(scene, w)
    x0, y0, x1, y1 = layers.window
    inner = (max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, w), min(y1 + m, h))
    X0, Y0, X1, Y1 = sub = (
        max(x0 - 2 * m, 0),
        max(y0 - 2 * m, 0),
        min(x1 + 2 * m, w),
        min(y1 + 2 * m, h),
    )
    sky = _sky_region(layers, sub)
    g = None
    if scene.glare > 0:
        g = glare_field(
            np.arange(X0, X1), np.arange(Y0, Y1), (w, h), np.asarray(scene.sun), scene.glare
        )
    comp = sky.copy()
    win = comp[y0 - Y0 : y1 - Y0, x0 - X0 : x1 - X0]
    win *= 1.0 - layers.sc_coverage
    win += layers.sc_radiance
    diff = _tone(comp, scene, g, w)
    if layers.sky is None and g is None:
        diff -= np.float32(_uniform(layers.sky_level, scene, w))
    else:
        diff -= _tone(sky, scene, g, w)
    ix0, iy0, ix1, iy1 = inner
    img[iy0:iy1, ix0:ix1] += diff[iy0 - Y0 : iy1 - Y0, ix0 - X0 : ix1 - X0]


def add_stars(
    img: np.ndarray,
    rng: np.random.Generator,
    *,
    sigma: float,
    gain: float,
    layers: RenderLayers | None = None,
) -> None:
    """Add (in place) a sparse star field, blurred by ``sigma`` px and times ``gain``.

    Star count is Poisson with a mean of :data:`STARS_PER_FULL_FRAME` per
    1920x1200 frame (scaled by area); brightness follows a steep power law, so most
    stars are faint and a few are bright; positions are sub-pixel (a bilinear splat,
    whose blur is separable). A star any of whose four pixels the spacecraft in
    ``layers`` touches is hidden.
    """
    h, w = img.shape
    n = rng.poisson(STARS_PER_FULL_FRAME * (w * h) / (FULL_WIDTH * 1200))
    if n == 0:
        return
    x = rng.uniform(0, w - 1, n)
    y = rng.uniform(0, h - 1, n)
    b = (0.08 + 0.9 * rng.random(n) ** 4) * gain
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    if layers is not None and layers.window is not None:
        keep = ~_touches(layers, x0, y0)
        x, y, b, x0, y0 = x[keep], y[keep], b[keep], x0[keep], y0[keep]
    import cv2

    r = _radius(sigma) if sigma >= 0.25 else 0
    g = cv2.getGaussianKernel(2 * r + 1, sigma, cv2.CV_32F).ravel() if r else np.ones(1)
    g = np.concatenate([g, [0.0]])  # a (2r + 2)-tap profile per axis: g[j] and g[j - 1]
    shifted = np.concatenate([[0.0], g[:-1]])

    def profile(f: np.ndarray) -> np.ndarray:
        return (1 - f)[:, None] * g[None, :] + f[:, None] * shifted[None, :]

    kx, ky = profile(x - x0), profile(y - y0)
    taps = np.arange(2 * r + 2) - r
    cols = (x0[:, None] + taps)[:, None, :]
    rows = (y0[:, None] + taps)[:, :, None]
    vals = (b[:, None, None] * ky[:, :, None] * kx[:, None, :]).astype(np.float32)
    rows, cols = np.broadcast_arrays(rows, cols)
    ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    np.add.at(img, (rows[ok], cols[ok]), vals[ok])


def _touches(layers: RenderLayers, x0: np.ndarray, y0: np.ndarray) -> np.ndarray:
    """Which 2x2 splats at (x0, y0) touch a pixel the spacecraft covers."""
    wx0, wy0, wx1, wy1 = layers.window
    cov = layers.sc_coverage > 0
    hit = np.zeros(len(x0), dtype=bool)
    for dx in (0, 1):
        for dy in (0, 1):
            u, v = x0 + dx - wx0, y0 + dy - wy0
            inside = (u >= 0) & (u < wx1 - wx0) & (v >= 0) & (v < wy1 - wy0)
            hit[inside] |= cov[v[inside], u[inside]]
    return hit


@lru_cache(maxsize=1)
def _quantiles() -> np.ndarray:
    """The 256 quantiles (k + 0.5) / 256 of the standard normal distribution."""
    return np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])


@lru_cache(maxsize=8)
def noise_table(noise_var: float) -> np.ndarray:
    """A 256-entry table such that the sum of two entries picked by two random bytes
    is zero-mean noise of variance ``noise_var``, in 8-bit levels (times 255).

    The table holds the 256 quantiles (k + 0.5) / 256 of a normal distribution,
    rescaled to variance ``noise_var / 2``: the sum of two is near-Gaussian (65,536
    equally likely pairs, tails to 3.8 sigma), and drawing it costs two table
    look-ups per pixel instead of a normal deviate (a quarter of the time)."""
    z = _quantiles() * (np.sqrt(noise_var / 2.0) / np.sqrt(np.mean(_quantiles() ** 2)) * 255.0)
    out = z.astype(np.float32)
    out.flags.writeable = False
    return out


def _quantise(img: np.ndarray, rng: np.random.Generator, noise_var: float, work) -> np.ndarray:
    """``round(255 * img + noise)`` clipped to 8 bits (OpenCV rounds half to even)."""
    import cv2

    h, w = img.shape
    n = h * w
    raw = rng.bit_generator.random_raw(-(-2 * n // 8)).view(np.uint8)
    table = noise_table(float(noise_var))
    za, zb = work.array("za", (h, w)), work.array("zb", (h, w))
    cv2.LUT(raw[:n].reshape(h, w), table, dst=za)
    cv2.LUT(raw[n : 2 * n].reshape(h, w), table, dst=zb)
    cv2.scaleAdd(img, 255.0, za, dst=za)
    return cv2.add(za, zb, dtype=cv2.CV_8U)


def vignette(img: np.ndarray, strength: float, work: EffectsWork) -> None:
    """Darken ``img`` (in place) towards the corners: times ``1 - strength * r**2``,
    ``r`` the distance from the centre over the half-diagonal."""
    fall = work.array("vignette", img.shape)
    np.multiply(work.radius2(img.shape), np.float32(-strength), out=fall)
    fall += np.float32(1.0)
    img *= fall


def jpeg_artefacts(img: np.ndarray, quality: int) -> np.ndarray:
    """``img`` (8-bit) through JPEG compression at ``quality`` and back."""
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any 8-bit gray image
        return img
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def apply_camera_effects(
    layers: RenderLayers, scene: SceneParams, camera: Camera, work: EffectsWork | None = None
) -> np.ndarray:
    """8-bit image from the linear layers of :class:`~satpose.render.renderer.Renderer`.

    Order: exposure, bloom of highlights, veiling glare, gamma, Gaussian blur
    (``look.blur_sigma`` px at 1920 wide, scaled with the width like a resized
    image), stars on the empty sky (blurred the same way, times the exposure: where
    the tone steps are linear, as in the synthetic look, that is the same as adding
    them first), vignetting (``scene.vignette``), white noise of variance
    ``look.noise_var``, round to 8 bits and clip, then JPEG artefacts at
    ``scene.jpeg_quality`` (if not 0). All randomness comes from ``scene.seed``;
    ``work`` keeps scratch arrays between calls.
    """
    look = scene.look
    work = work or EffectsWork()
    w, h = layers.size
    rng = np.random.default_rng(scene.seed)
    img = work.array("img", (h, w))
    _sky(layers, scene, img)
    _add_spacecraft(layers, scene, img)
    if look.stars and scene.earth is None:
        sigma = look.blur_sigma * camera.width / FULL_WIDTH
        add_stars(img, rng, sigma=sigma, gain=scene.exposure, layers=layers)
    if scene.vignette > 0:
        vignette(img, scene.vignette, work)
    out = _quantise(img, rng, look.noise_var, work)
    return jpeg_artefacts(out, scene.jpeg_quality) if scene.jpeg_quality > 0 else out


__all__ = [
    "EffectsWork",
    "add_stars",
    "apply_camera_effects",
    "glare_field",
    "jpeg_artefacts",
    "noise_table",
    "veiling_glare",
    "vignette",
]
