"""The raw output of one render, before camera effects, kept compact: the sky (what
lies behind the spacecraft, often at a reduced resolution) and the spacecraft in the
window of pixels it covers. Full-frame layers are made on demand."""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

from satpose.geometry import Camera, project_camera_points, transform_points

BACKGROUND_DEPTH = 1.0e4  # depth where no spacecraft is
SAMPLES = 4  # MSAA samples; a mask pixel is one that at least one sample covers
#: A resolved pixel that one of the SAMPLES samples covers has coverage 1/SAMPLES.
MASK_COVERAGE = 0.5 / SAMPLES


def upsample(low: np.ndarray, scale: int, size: tuple[int, int]) -> np.ndarray:
    """``low`` enlarged ``scale`` times and cut to ``size`` (W, H), with the exact
    pixel-centre mapping ``u_low = (u + 0.5) / scale - 0.5`` (cv2.resize's)."""
    import cv2

    if scale == 1:
        return low[: size[1], : size[0]]
    h, w = low.shape[:2]
    up = cv2.resize(low, (w * scale, h * scale), interpolation=cv2.INTER_LINEAR)
    return up[: size[1], : size[0]]


@dataclass
class RenderLayers:
    """One render in the pixels of the output camera (``size`` = W, H).

    ``sky`` is the linear radiance behind the spacecraft at ``1 / sky_scale`` of the
    resolution (``None``: a uniform ``sky_level``), ``sky_earth`` the Earth's coverage
    there (``None``: no Earth). ``window`` ``(x0, y0, x1, y1)`` (exclusive ends, or
    ``None`` when the spacecraft is out of view) holds the spacecraft: its
    coverage-weighted radiance ``sc_radiance``, its coverage ``sc_coverage`` (share of
    each pixel) and its camera depth, all float32 of the window's shape: either
    ``sc_zsum``, the coverage-weighted mean of ``z - z_ref`` over the pixel's samples
    (depth is computed where needed), or the depth itself in ``sc_depth_given``.
    """

    size: tuple[int, int]
    sky: np.ndarray | None
    sky_level: float
    sky_scale: int
    sky_earth: np.ndarray | None
    window: tuple[int, int, int, int] | None
    sc_radiance: np.ndarray
    sc_coverage: np.ndarray
    sc_zsum: np.ndarray | None = None
    z_ref: float = 0.0
    sc_depth_given: np.ndarray | None = None

    def depth_part(self, rows: slice, cols: slice) -> np.ndarray:
        """Camera depth of window pixels ``[rows, cols]`` (``BACKGROUND_DEPTH`` where
        uncovered)."""
        if self.sc_depth_given is not None:
            return self.sc_depth_given[rows, cols]
        cov, zsum = self.sc_coverage[rows, cols], self.sc_zsum[rows, cols]
        depth = np.float32(self.z_ref) + zsum / np.maximum(cov, np.float32(1e-6))
        return np.where(cov > 0, depth, np.float32(BACKGROUND_DEPTH)).astype(np.float32)

    @property
    def sc_depth(self) -> np.ndarray:
        """Camera depth over the window (``BACKGROUND_DEPTH`` where uncovered)."""
        return self.depth_part(slice(None), slice(None))

    @property
    def window_mask(self) -> np.ndarray:
        """uint8 0 / 255 mask of the window."""
        return ((self.sc_coverage >= MASK_COVERAGE) * np.uint8(255)).astype(np.uint8)

    def _full(self, fill: float, inner: np.ndarray, dtype=np.float32) -> np.ndarray:
        w, h = self.size
        out = np.full((h, w), fill, dtype=dtype)
        if self.window is not None:
            x0, y0, x1, y1 = self.window
            out[y0:y1, x0:x1] = inner
        return out

    def sky_full(self) -> np.ndarray:
        """(H, W) float32 radiance of the sky alone."""
        w, h = self.size
        if self.sky is None:
            return np.full((h, w), self.sky_level, dtype=np.float32)
        return np.ascontiguousarray(upsample(self.sky, self.sky_scale, self.size))

    @property
    def radiance(self) -> np.ndarray:
        """(H, W) float32 linear radiance: the spacecraft composited over the sky."""
        rad = self.sky_full()
        if self.window is not None:
            x0, y0, x1, y1 = self.window
            sky = rad[y0:y1, x0:x1]
            rad[y0:y1, x0:x1] = sky * (1.0 - self.sc_coverage) + self.sc_radiance
        return rad

    @property
    def coverage(self) -> np.ndarray:
        """(H, W) float32 spacecraft share of each pixel."""
        return self._full(0.0, self.sc_coverage)

    @property
    def mask(self) -> np.ndarray:
        """(H, W) uint8 mask, 255 where coverage > 0 (one MSAA sample or more)."""
        return self._full(0, self.window_mask, np.uint8)

    @property
    def depth(self) -> np.ndarray:
        """(H, W) float32 camera z of the spacecraft (``BACKGROUND_DEPTH`` elsewhere)."""
        return self._full(BACKGROUND_DEPTH, self.sc_depth)

    @property
    def earth(self) -> np.ndarray:
        """(H, W) float32 Earth coverage, less what the spacecraft hides."""
        w, h = self.size
        if self.sky_earth is None:
            return np.zeros((h, w), dtype=np.float32)
        earth = np.ascontiguousarray(upsample(self.sky_earth, self.sky_scale, self.size))
        if self.window is not None:
            x0, y0, x1, y1 = self.window
            earth[y0:y1, x0:x1] *= 1.0 - self.sc_coverage
        return earth


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def mask_png(layers: RenderLayers) -> bytes:
    """The full-frame mask as a 1-bit grayscale PNG (decodes to 0 / 255).

    Written here rather than with cv2.imencode because only the window's rows hold
    anything: packing them and deflating (level 1) the mostly empty rows takes a
    quarter of OpenCV's time for the whole frame, for a file of the same size."""
    w, h = layers.size
    rows = np.zeros((h, 1 + (w + 7) // 8), np.uint8)  # filter byte 0, then the bits
    if layers.window is not None:
        x0, y0, x1, y1 = layers.window
        band = np.zeros((y1 - y0, w), np.uint8)
        band[:, x0:x1] = layers.sc_coverage >= MASK_COVERAGE
        rows[y0:y1, 1:] = np.packbits(band, axis=1)
    header = struct.pack(">IIBBBBB", w, h, 1, 0, 0, 0, 0)  # 1-bit gray, no interlace
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            _png_chunk(b"IHDR", header),
            _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), 1)),
            _png_chunk(b"IEND", b""),
        ]
    )


def keypoint_visibility(
    layers: RenderLayers,
    q: np.ndarray,
    r: np.ndarray,
    camera: Camera,
    keypoints: np.ndarray | None = None,
    slack: float = 0.03,
) -> np.ndarray:
    """(K,) bools: each of ``keypoints`` (default Tango's 11) in the image and not
    hidden by the spacecraft itself.

    A keypoint is hidden when every rendered surface in its 3x3 pixel neighbourhood
    is clearly nearer the camera than the keypoint (by ``slack``, 3 cm for Tango, plus
    three pixel footprints); the neighbourhood keeps corners on the silhouette visible.
    """
    if keypoints is None:
        from satpose.tango import KEYPOINTS as keypoints

    p = transform_points(keypoints, q, r)
    uv, _ = project_camera_points(p, camera)
    w, h = layers.size
    out = np.zeros(len(keypoints), dtype=bool)
    for k, ((u, v), z) in enumerate(zip(uv, p[:, 2], strict=True)):
        if not (np.isfinite(u) and -0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5 and z > 0):
            continue
        out[k] = _farthest_around(layers, int(round(u)), int(round(v))) >= z - (
            slack + 3.0 * z / camera.fx
        )
    return out


def _farthest_around(layers: RenderLayers, u: int, v: int) -> float:
    """Largest depth in the 3x3 neighbourhood of pixel (u, v) inside the image."""
    w, h = layers.size
    us, vs = (max(u - 1, 0), min(u + 2, w)), (max(v - 1, 0), min(v + 2, h))
    if layers.window is None:
        return BACKGROUND_DEPTH
    x0, y0, x1, y1 = layers.window
    if us[0] < x0 or vs[0] < y0 or us[1] > x1 or vs[1] > y1:
        return BACKGROUND_DEPTH  # part of the neighbourhood lies outside the window
    return float(
        layers.depth_part(slice(vs[0] - y0, vs[1] - y0), slice(us[0] - x0, us[1] - x0)).max()
    )


__all__ = [
    "BACKGROUND_DEPTH",
    "MASK_COVERAGE",
    "SAMPLES",
    "RenderLayers",
    "keypoint_visibility",
    "mask_png",
    "upsample",
]
