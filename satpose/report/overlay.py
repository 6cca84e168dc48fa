"""Pose overlays: the projected wireframe of the spacecraft (Tango by default), body axes
and boxes of the true and the estimated pose drawn over an image (OpenCV, anti-aliased,
sub-pixel)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from satpose.geometry import Camera, project_points
from satpose.spacecraft import Spacecraft, builtin

TRUE_COLOUR = (80, 220, 60)  # BGR green
EST_COLOUR = (40, 140, 255)  # BGR orange
AXIS_LENGTH_M = 0.6  # drawn body axes, metres (Tango is about 1.1 m across)
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_AXIS_NAMES = ("x", "y", "z")


@dataclass(frozen=True)
class Pose:
    """A pose to draw: ``q`` (4,) scalar first, ``r`` (3,) metres, optional ``box`` (4,)."""

    q: np.ndarray
    r: np.ndarray
    box: np.ndarray | None = None


def clip_segment(
    p0: np.ndarray, p1: np.ndarray, width: int, height: int, margin: float = 2.0
) -> tuple[np.ndarray, np.ndarray] | None:
    """The part of segment p0-p1 inside the image (Liang-Barsky), or None.

    Written by hand because ``cv2.clipLine`` takes 32-bit integer points, and a point
    just in front of the camera can project far outside that range.
    """
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
        return None
    d = p1 - p0
    lo = (-margin, -margin)
    hi = (width - 1 + margin, height - 1 + margin)
    t0, t1 = 0.0, 1.0
    for k in range(2):
        for p, q in ((-d[k], p0[k] - lo[k]), (d[k], hi[k] - p0[k])):
            if p == 0.0:
                if q < 0.0:
                    return None
                continue
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return None
    return p0 + t0 * d, p0 + t1 * d


def _line(img: np.ndarray, a: np.ndarray, b: np.ndarray, colour, thickness: int, arrow=False):
    seg = clip_segment(a, b, img.shape[1], img.shape[0])
    if seg is None:
        return
    s = float(1 << _SHIFT)
    pa = tuple(int(round(v * s)) for v in seg[0])
    pb = tuple(int(round(v * s)) for v in seg[1])
    if arrow:
        cv2.arrowedLine(img, pa, pb, colour, thickness, cv2.LINE_AA, _SHIFT, tipLength=0.15)
    else:
        cv2.line(img, pa, pb, colour, thickness, cv2.LINE_AA, _SHIFT)


def draw_pose(
    img: np.ndarray,
    pose: Pose,
    camera: Camera,
    colour: tuple[int, int, int],
    thickness: int = 1,
    axis_length: float | None = None,
    spacecraft: Spacecraft | None = None,
) -> np.ndarray:
    """Draw one pose in place on a BGR uint8 image: the ``spacecraft``'s wireframe
    (its ``edges``; its keypoints as dots where it has none; default Tango), body axes
    (labelled, ``axis_length`` m: default the spacecraft's span), box.

    ``camera`` must describe ``img`` (scale it with ``Camera.scaled`` for resized
    images). Points behind the camera are skipped, never mirrored.
    """
    sc = spacecraft or builtin("tango")
    if axis_length is None:
        axis_length = AXIS_LENGTH_M if sc.name == "tango" else float(sc.span)
    if img.shape[1] != camera.width or img.shape[0] != camera.height:
        camera = camera.scaled(img.shape[1], img.shape[0])
    uv = project_points(sc.keypoints, pose.q, pose.r, camera)
    for i, j in sc.edges:
        _line(img, uv[i], uv[j], colour, thickness)
    if not sc.edges:
        for p in uv[np.isfinite(uv).all(1)]:
            centre = tuple(int(round(v * (1 << _SHIFT))) for v in p)
            cv2.circle(img, centre, (thickness + 2) << _SHIFT, colour, -1, cv2.LINE_AA, _SHIFT)
    axes_body = np.vstack([np.zeros(3), np.eye(3) * axis_length])
    uva = project_points(axes_body, pose.q, pose.r, camera)
    font_scale = max(0.35, img.shape[0] / 900.0)
    for k in range(3):
        _line(img, uva[0], uva[k + 1], colour, thickness + 1, arrow=True)
        tip = uva[k + 1]
        if np.all(np.isfinite(tip)) and 0 <= tip[0] < img.shape[1] and 0 <= tip[1] < img.shape[0]:
            cv2.putText(
                img,
                _AXIS_NAMES[k],
                (int(tip[0]) + 3, int(tip[1]) - 3),
                cv2.FONT_HERSHEY_SIMPLEX,
                font_scale,
                colour,
                1,
                cv2.LINE_AA,
            )
    if pose.box is not None and np.all(np.isfinite(pose.box)):
        x0, y0, x1, y1 = (float(v) for v in pose.box)
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        for k in range(4):
            _line(img, corners[k], corners[(k + 1) % 4], colour, thickness)
    return img


def to_bgr(image: np.ndarray) -> np.ndarray:
    """A BGR uint8 copy of a grayscale, BGR or BGRA image (float images in [0, 1] or [0, 255])."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        scale = 255.0 if img.size and float(np.nanmax(img)) <= 1.0 else 1.0
        img = np.clip(np.nan_to_num(img.astype(np.float64)) * scale, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img.copy()


def draw_overlay(
    image: np.ndarray,
    camera: Camera,
    true: Pose | None,
    estimated: Pose | None,
    caption: str | Sequence[str] = (),
    spacecraft: Spacecraft | None = None,
) -> np.ndarray:
    """A BGR copy of ``image`` with the true pose (green) and the estimate (orange) of
    the ``spacecraft`` (default Tango) drawn over it, a legend, and optional caption
    lines in the top-left corner."""
    img = to_bgr(image)
    thick = max(1, round(img.shape[0] / 500))
    if true is not None:
        draw_pose(img, true, camera, TRUE_COLOUR, thick, spacecraft=spacecraft)
    if estimated is not None:
        draw_pose(img, estimated, camera, EST_COLOUR, thick, spacecraft=spacecraft)
    lines: list[tuple[str, tuple[int, int, int]]] = []
    if true is not None:
        lines.append(("true", TRUE_COLOUR))
    if estimated is not None:
        lines.append(("estimated", EST_COLOUR))
    lines += [(c, (235, 235, 235)) for c in ([caption] if isinstance(caption, str) else caption)]
    scale = max(0.4, img.shape[0] / 800.0)
    step = int(22 * scale) + 4
    for n, (text, colour) in enumerate(lines):
        org = (8, 8 + step * (n + 1) - 6)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return img
