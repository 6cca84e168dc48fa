"""Projection of body-frame points through a pose and a camera.

Hand-written (vectorised over poses) rather than a loop of ``cv2.projectPoints``
calls, so that N poses x M points project in one numpy expression and points at
or behind the camera are flagged instead of being mirrored into the image. The
tests check it against ``cv2.projectPoints``.
"""

from __future__ import annotations

import warnings

import numpy as np

from satpose.geometry.camera import Camera
from satpose.geometry.quaternion import matrix_from_quat

MIN_DEPTH = 1e-6  # metres; points closer than this (or behind) are not projected


def transform_points(points_body: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Body points ``(M, 3)`` to camera frame ``(N, M, 3)``: ``p_cam = R(q) p + r``.

    Single poses ``q (4,)``, ``r (3,)`` give ``(M, 3)``; a single q with a batch of r
    (or the reverse) broadcasts.
    """
    points_body = np.asarray(points_body, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if q.shape[-1:] != (4,) or r.shape[-1:] != (3,) or q.ndim > 2 or r.ndim > 2:
        raise ValueError(f"expected q (N, 4) and r (N, 3), got {q.shape} and {r.shape}")
    if points_body.ndim != 2 or points_body.shape[1] != 3:
        raise ValueError(f"expected body points (M, 3), got {points_body.shape}")
    single = q.ndim == 1 and r.ndim == 1
    R = matrix_from_quat(np.atleast_2d(q))
    p = np.einsum("nij,mj->nmi", R, points_body) + np.atleast_2d(r)[:, None, :]
    return p[0] if single else p


def distort_normalized(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV's radial-tangential model (k1, k2, p1, p2, k3) to normalised points."""
    k1, k2, p1, p2, k3 = np.asarray(dist, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def project_camera_points(
    points_cam: np.ndarray, camera: Camera, *, strict: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``(..., 3)`` to pixels ``(..., 2)`` and a validity mask.

    Points with depth below :data:`MIN_DEPTH` get NaN pixels and ``False`` in the
    mask, and so do points so far off axis that the distortion model folds them
    back (see :attr:`Camera.max_normalized_radius`; never inside the field of view
    of a real lens). ``strict=True`` raises ValueError for either instead.
    """
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[..., 2]
    valid = z > MIN_DEPTH
    if strict and not np.all(valid):
        raise ValueError(f"{int((~valid).sum())} point(s) at or behind the camera")
    zs = np.where(valid, z, 1.0)
    xy = p[..., :2] / zs[..., None]
    if camera.has_distortion:
        folded = valid & (np.hypot(xy[..., 0], xy[..., 1]) > camera.max_normalized_radius)
        if strict and np.any(folded):
            raise ValueError(
                f"{int(folded.sum())} point(s) too far off axis for the distortion model"
            )
        valid = valid & ~folded
        xy = distort_normalized(xy, camera.dist_coeffs)
    uv = np.stack([camera.fx * xy[..., 0] + camera.cx, camera.fy * xy[..., 1] + camera.cy], -1)
    uv[~valid] = np.nan
    return uv, valid


def project_points(
    points_body: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    camera: Camera,
    *,
    strict: bool = False,
) -> np.ndarray:
    """Pixels of body points ``(M, 3)`` under poses ``q (N, 4)``, ``r (N, 3)``: ``(N, M, 2)``.

    q is ``q_vbs2tango`` (scalar first), ``p_cam = R(q) p_body + r`` in OpenCV axes,
    then distortion, then K. Single poses give ``(M, 2)``. Points at or behind the
    camera come back as NaN (never mirrored into the image), as do points that the
    distortion model would fold back into it; ``strict=True`` raises ValueError for
    them instead.
    """
    uv, _ = project_camera_points(transform_points(points_body, q, r), camera, strict=strict)
    return uv


def backproject(uv: np.ndarray, depth: np.ndarray, camera: Camera) -> np.ndarray:
    """Pixels ``(..., 2)`` at depth z ``(...)`` to camera-frame points ``(..., 3)``.

    Inverts K and the distortion (iteratively, via ``cv2.undistortPoints``).
    """
    uv = np.asarray(uv, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    if camera.has_distortion:
        import cv2

        flat = uv.reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
            xy = cv2.undistortPointsIter(flat, camera.K, camera.dist_coeffs, None, None, crit)
        else:  # OpenCV 5 folded the iterative variant into undistortPoints
            xy = cv2.undistortPoints(flat, camera.K, camera.dist_coeffs, criteria=crit)
        xy = xy.reshape(uv.shape)
    else:
        xy = np.stack(
            [(uv[..., 0] - camera.cx) / camera.fx, (uv[..., 1] - camera.cy) / camera.fy], -1
        )
    return np.concatenate([xy * depth[..., None], depth[..., None]], axis=-1)


def bbox_of_points(uv: np.ndarray) -> np.ndarray:
    """Axis-aligned box ``(..., 4)`` (x_min, y_min, x_max, y_max) of pixels ``(..., M, 2)``,
    ignoring NaN points (NaN when no point is valid)."""
    uv = np.asarray(uv, dtype=np.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows give NaN: intended
        return np.concatenate([np.nanmin(uv, axis=-2), np.nanmax(uv, axis=-2)], axis=-1)


def pose_box(points_body: np.ndarray, q: np.ndarray, r: np.ndarray, camera: Camera) -> np.ndarray:
    """The box ``(N, 4)`` of body points projected under poses ``q (N, 4)``, ``r (N, 3)``
    in the image's box convention (:func:`pixel_box`); NaN where no point projects (a
    pose behind the camera). Single poses give ``(4,)``."""
    return pixel_box(project_points(points_body, q, r, camera), camera)


def pixel_box(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """The box ``(..., 4)`` of pixels ``(..., M, 2)`` in the image's box convention: the
    outer edges of the pixels they fall in (centres +- 0.5, as
    :func:`satpose.data.boxes.mask_bbox`), clipped to the image; NaN points ignored."""
    box = bbox_of_points(uv) + np.array([-0.5, -0.5, 0.5, 0.5])
    hi = np.array([camera.width, camera.height] * 2, dtype=np.float64) - 0.5
    return np.clip(box, -0.5, hi)
