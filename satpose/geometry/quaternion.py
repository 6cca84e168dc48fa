"""Quaternion helpers. Convention: scalar first ``[qw, qx, qy, qz]``, Hamilton.

``matrix_from_quat(q)`` is the standard rotation matrix of q; with SPEED's
``q_vbs2tango`` it maps body to camera: ``p_cam = R @ p_body + r``.

SciPy's :class:`~scipy.spatial.transform.Rotation` is scalar last; the only
conversion happens in :func:`to_scipy` / :func:`from_scipy`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_EPS = 1e-12


def to_scipy(q: np.ndarray) -> Rotation:
    """Scalar-first quaternion(s) ``(..., 4)`` to a SciPy Rotation (the one boundary)."""
    q = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def from_scipy(rot: Rotation) -> np.ndarray:
    """SciPy Rotation to scalar-first quaternion(s) (the one boundary)."""
    return np.asarray(rot.as_quat())[..., [3, 0, 1, 2]]


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s); raises ValueError for a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < _EPS):
        raise ValueError("quaternion is zero or not finite")
    return q / n


def canonical(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) with qw >= 0 (q and -q are the same attitude)."""
    q = normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (scalar first); rotation by b, then by a."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(..., 3, 3)`` of scalar-first quaternion(s) ``(..., 4)``.

    The input is normalised first, so any non-zero quaternion is accepted.
    """
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion(s) of rotation matrix(ces), with qw >= 0."""
    return canonical(from_scipy(Rotation.from_matrix(np.asarray(R, dtype=np.float64))))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle in radians between attitudes, in [0, pi]; q and -q are equal.

    Uses ``2 atan2(|vec(conj(a) b)|, |<a, b>|)`` on normalised inputs instead of
    ``2 arccos(|<a, b>|)``: the same value, but accurate to rounding near 0, where
    arccos of a dot product close to 1 loses half the digits.
    """
    a = normalize(a)
    b = normalize(b)
    d = multiply(conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` attitudes uniform on SO(3) (Shoemake's method), scalar first."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    return np.stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ],
        axis=-1,
    )[:, [3, 0, 1, 2]]


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Scalar-first quaternion(s) of a rotation by ``angle`` (rad) about ``axis``."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)
