"""What the pose network regresses: a crop-relative translation and an allocentric
attitude, so that a pose comes out right from a crop at any place and scale.

Translation ``t_param = (du, dv, log_s)`` for a crop window of ``w x h`` full-image
pixels centred at pixel ``(cu, cv)``:

- ``du = (u_o - cu) / w`` and ``dv = (v_o - cv) / h`` where ``(u_o, v_o)`` is the
  projection of the body origin (with the camera's distortion) in the full image:
  the offset of the spacecraft origin from the crop centre in crop-size units;
- ``log_s = log(z * w / fx)``: the depth normalised by the crop scale. The
  spacecraft spans about ``fx * D / z`` pixels, so ``z * w / fx`` is roughly the
  crop size in metres at the object, which does not change when the same view is
  cropped at another place, scale or image resolution.

Decoding inverts each step: the origin pixel from the crop, the depth from the
crop width, then back-projection through K and the distortion
(:func:`satpose.geometry.backproject`).

Rotation ``q_param``: the allocentric attitude ``q_allo = q_ray^-1 * q``, where
``q_ray`` is the smallest rotation taking the optical axis to the ray through the
body origin. A spacecraft moved across the image with a fixed allocentric attitude
looks (nearly) the same in its crop, so the network output does not depend on
where the crop was taken. ``q_param`` is returned with ``qw >= 0``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from satpose.geometry import (
    Camera,
    CropTransform,
    backproject,
    canonical,
    conjugate,
    multiply,
    normalize,
)
from satpose.geometry.projection import project_camera_points


def crops_to_array(
    crop: CropTransform | Sequence[CropTransform] | np.ndarray, n: int
) -> np.ndarray:
    """Crops as an ``(n, 6)`` array ``(x0, y0, width, height, out_w, out_h)``."""
    if isinstance(crop, CropTransform):
        a = crop.as_array()[None]
    elif isinstance(crop, np.ndarray):
        a = np.atleast_2d(np.asarray(crop, dtype=np.float64))
    else:
        a = np.stack([c.as_array() for c in crop])
    if a.shape[0] == 1 and n > 1:
        a = np.repeat(a, n, axis=0)
    if a.shape != (n, 6):
        raise ValueError(f"expected {n} crops, got array of shape {a.shape}")
    return a


def _crop_centre_size(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    size = c[:, 2:4]
    centre = c[:, 0:2] + 0.5 * size - 0.5
    return centre, size


def ray_quaternion(r: np.ndarray) -> np.ndarray:
    """Smallest rotation ``(N, 4)`` taking the optical axis (0, 0, 1) to the
    direction of ``r (N, 3)``: ``q = normalize([1 + d_z, -d_y, d_x, 0])``."""
    r = np.atleast_2d(np.asarray(r, dtype=np.float64))
    d = r / np.linalg.norm(r, axis=-1, keepdims=True)
    q = np.stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))], axis=-1)
    return normalize(q)


def egocentric_to_allocentric(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``q_allo = q_ray(r)^-1 * q`` with ``qw >= 0``."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    return canonical(multiply(conjugate(ray_quaternion(r)), normalize(q)))


def allocentric_to_egocentric(q_allo: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``q = q_ray(r) * q_allo`` (unit, sign as it comes)."""
    q_allo = np.atleast_2d(np.asarray(q_allo, dtype=np.float64))
    return multiply(ray_quaternion(r), normalize(q_allo))


def encode_translation(r: np.ndarray, crop, camera: Camera) -> np.ndarray:
    """Camera-frame positions ``(N, 3)`` to ``t_param (N, 3)`` for the crops."""
    r = np.atleast_2d(np.asarray(r, dtype=np.float64))
    c = crops_to_array(crop, len(r))
    uv, valid = project_camera_points(r, camera)
    if not np.all(valid):
        raise ValueError("body origin at or behind the camera")
    centre, size = _crop_centre_size(c)
    duv = (uv - centre) / size
    log_s = np.log(r[:, 2] * size[:, 0] / camera.fx)
    return np.concatenate([duv, log_s[:, None]], axis=-1)


def decode_translation(t_param: np.ndarray, crop, camera: Camera) -> np.ndarray:
    """``t_param (N, 3)`` back to camera-frame positions ``(N, 3)``, metres."""
    t = np.atleast_2d(np.asarray(t_param, dtype=np.float64))
    c = crops_to_array(crop, len(t))
    centre, size = _crop_centre_size(c)
    uv = centre + t[:, :2] * size
    z = np.exp(t[:, 2]) * camera.fx / size[:, 0]
    return backproject(uv, z, camera)


def encode_pose(
    q: np.ndarray, r: np.ndarray, crop, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """Pose labels ``q (N, 4)`` (q_vbs2tango), ``r (N, 3)`` to the network targets
    ``(t_param (N, 3), q_param (N, 4))`` for crops ``crop`` (one CropTransform, a
    sequence of them, or an ``(N, 6)`` array) of images from ``camera``."""
    r2 = np.atleast_2d(np.asarray(r, dtype=np.float64))
    return encode_translation(r2, crop, camera), egocentric_to_allocentric(q, r2)


def warp_targets(
    t_param: np.ndarray, q_param: np.ndarray, affine: np.ndarray, side: int
) -> tuple[np.ndarray, np.ndarray]:
    """The targets ``(t_param (3,), q_param (4,))`` of a square crop of ``side`` pixels
    after the crop is warped by the similarity ``affine`` (2x3, crop pixels, as
    ``cv2.warpAffine`` takes it): the origin's offset follows the warp, ``log_s`` falls
    by the log of its zoom and the allocentric attitude turns about the optical axis by
    its angle (``q' = q_z(psi) * q``; image axes x right, y down, as the camera's).

    Exact where the body origin lies on the optical axis; elsewhere the turn is about
    the crop's centre, not the origin's ray, so the view is off by the ray's tilt
    (tests/model/test_pose_param.py measures it). Written here because the targets are
    satpose's own crop-relative parametrisation."""
    m = np.asarray(affine, dtype=np.float64)
    t = np.asarray(t_param, dtype=np.float64).reshape(3)
    zoom, psi = float(np.hypot(m[0, 0], m[1, 0])), float(np.arctan2(m[1, 0], m[0, 0]))
    c = (side - 1) / 2.0
    origin = m[:, :2] @ (c + t[:2] * side) + m[:, 2]
    t2 = np.array([*(origin - c) / side, t[2] - np.log(zoom)])
    turn = np.array([[np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)]])
    q2 = canonical(multiply(turn, normalize(np.asarray(q_param, dtype=np.float64)[None])))
    return t2, q2[0]


def decode_pose(
    t_param: np.ndarray, q_param: np.ndarray, crop, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """Network outputs back to ``(q (N, 4), r (N, 3))`` in the camera frame.

    The ray of the decoded position turns the allocentric attitude into
    ``q_vbs2tango``; ``q_param`` need not be normalised.
    """
    r = decode_translation(t_param, crop, camera)
    return allocentric_to_egocentric(q_param, r), r
