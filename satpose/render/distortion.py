"""Rendering through a distorted camera (SPEED+): a slightly larger pinhole image is
rasterised and remapped with ``cv2.remap`` through the exact inverse of the
distortion, so that rendered points land where ``project_points`` puts them."""

from __future__ import annotations

import numpy as np

from satpose.geometry import Camera, backproject, project_camera_points
from satpose.render.layers import BACKGROUND_DEPTH, MASK_COVERAGE

Maps = tuple[np.ndarray, np.ndarray]


def pinhole_plan(camera: Camera) -> tuple[Camera, Maps | None]:
    """The pinhole camera to rasterise with, and the remap from it to ``camera``.

    Without distortion the pinhole is the camera itself. With distortion it is a
    pinhole with the same focal lengths whose image covers the undistorted
    footprint of every output pixel; ``map_x, map_y`` hold, per output pixel,
    the pinhole pixel that sees the same ray (exact inverse of the distortion).
    """
    if not camera.has_distortion:
        return camera, None
    w, h = camera.width, camera.height
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xy = backproject(np.stack([uu, vv], -1), np.ones((h, w)), camera)[..., :2]
    x0, y0 = xy[..., 0].min(), xy[..., 1].min()
    x1, y1 = xy[..., 0].max(), xy[..., 1].max()
    cx = -camera.fx * x0 + 2.0
    cy = -camera.fy * y0 + 2.0
    pw = int(np.ceil(camera.fx * (x1 - x0))) + 5
    ph = int(np.ceil(camera.fy * (y1 - y0))) + 5
    pinhole = Camera(camera.fx, camera.fy, float(cx), float(cy), pw, ph)
    map_x = (camera.fx * xy[..., 0] + cx).astype(np.float32)
    map_y = (camera.fy * xy[..., 1] + cy).astype(np.float32)
    return pinhole, (map_x, map_y)


def low_maps(maps: Maps, scale: int) -> Maps:
    """The remap at ``1 / scale`` of the resolution: per low-resolution output pixel,
    the low-resolution pinhole pixel that sees the same ray."""
    import cv2

    h, w = (-(-n // scale) for n in maps[0].shape)
    out = []
    for m in maps:
        full = np.pad(m, ((0, h * scale - m.shape[0]), (0, w * scale - m.shape[1])), mode="edge")
        low = cv2.resize(full, (w, h), interpolation=cv2.INTER_LINEAR) if scale > 1 else full
        out.append(((low + 0.5) / scale - 0.5).astype(np.float32))
    return out[0], out[1]


def output_window(
    window: tuple[int, int, int, int], pinhole: Camera, camera: Camera
) -> tuple[int, int, int, int] | None:
    """The output pixels that see the pinhole ``window``: the box of its outline seen
    through the distortion, plus 2 px (None when none is in the image)."""
    x0, y0, x1, y1 = window
    t = np.linspace(0.0, 1.0, 64)
    u = np.concatenate([x0 + t * (x1 - x0), np.full(64, x1), x1 - t * (x1 - x0), np.full(64, x0)])
    v = np.concatenate([np.full(64, y0), y0 + t * (y1 - y0), np.full(64, y1), y1 - t * (y1 - y0)])
    # pixel edges: centre u covers [u - 0.5, u + 0.5]
    rays = np.stack(
        [(u - 0.5 - pinhole.cx) / pinhole.fx, (v - 0.5 - pinhole.cy) / pinhole.fy, np.ones_like(u)],
        -1,
    )
    uv, ok = project_camera_points(rays, camera)
    if not ok.any():
        return None
    ox0 = max(int(np.floor(uv[ok, 0].min())) - 2, 0)
    oy0 = max(int(np.floor(uv[ok, 1].min())) - 2, 0)
    ox1 = min(int(np.ceil(uv[ok, 0].max())) + 3, camera.width)
    oy1 = min(int(np.ceil(uv[ok, 1].max())) + 3, camera.height)
    return (ox0, oy0, ox1, oy1) if ox0 < ox1 and oy0 < oy1 else None


def remap_window(maps: Maps, window, out_window, rad, cov, depth):
    """Radiance, coverage (bilinear) and depth (nearest) of a pinhole window in the
    output window; depth ``BACKGROUND_DEPTH`` outside the mask."""
    import cv2

    x0, y0 = window[:2]
    ox0, oy0, ox1, oy1 = out_window
    mx = maps[0][oy0:oy1, ox0:ox1] - np.float32(x0)
    my = maps[1][oy0:oy1, ox0:ox1] - np.float32(y0)
    lin = cv2.remap(np.dstack([rad, cov]), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    d = cv2.remap(
        depth.astype(np.float32),
        mx,
        my,
        cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=BACKGROUND_DEPTH,
    )
    rad, cov = np.ascontiguousarray(lin[..., 0]), np.ascontiguousarray(lin[..., 1])
    return rad, cov, np.where(cov >= MASK_COVERAGE, d, BACKGROUND_DEPTH).astype(np.float32)


__all__ = ["low_maps", "output_window", "pinhole_plan", "remap_window"]
