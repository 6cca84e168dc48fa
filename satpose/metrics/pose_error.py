"""Pose errors and the Kelvins SPEED / SPEED+ scores.

One signature style: ``f(estimate, ground_truth)``, batch-first. Quaternions are
``(N, 4)`` scalar first, translations ``(N, 3)`` in metres, boxes ``(N, 4)``
``(x_min, y_min, x_max, y_max)`` in pixels. Single ``(4,)`` / ``(3,)`` inputs give a
scalar; a single input against a batch broadcasts. NaN inputs give NaN outputs (a
missing prediction stays visible); zero quaternions and zero ground-truth
translations raise ValueError, since they have no meaning.
"""

from __future__ import annotations

import numpy as np

from satpose.geometry.quaternion import conjugate, multiply

#: SPEED+ (2021) thresholds, as in SLAB's scoring code: a term below its threshold
#: counts as 0 (the accuracy of the lab's ground truth).
SPEEDPLUS_ROT_THRESHOLD_DEG: float = 0.169
SPEEDPLUS_T_REL_THRESHOLD: float = 2.173e-3


def _as_batch(x: np.ndarray, dim: int, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim not in (1, 2) or x.shape[-1] != dim:
        raise ValueError(f"{name}: expected shape ({dim},) or (N, {dim}), got {x.shape}")
    return x


def _out(x: np.ndarray) -> np.ndarray | np.float64:
    """0-d results as a numpy scalar, everything else as an array."""
    return x[()] if x.ndim == 0 else x


def rotation_error_rad(q_est: np.ndarray, q_gt: np.ndarray) -> np.ndarray | np.float64:
    """Geodesic attitude error ``2 arccos(|<q_est, q_gt>|)`` in radians, in [0, pi].

    Evaluated as ``2 atan2(|vec(d)|, |w(d)|)`` with ``d = conj(q_est) * q_gt``: the
    same angle, but exact to rounding near 0, where arccos of a dot product close to
    1 loses half its digits (1e-8 rad comes out as 1e-8, not 0).
    atan2 is unchanged when both arguments scale, so non-unit quaternions need no
    normalisation (only non-zero length); q and -q give the same error.
    """
    a = _as_batch(q_est, 4, "q_est")
    b = _as_batch(q_gt, 4, "q_gt")
    for q, name in ((a, "q_est"), (b, "q_gt")):
        if np.any(np.linalg.norm(q, axis=-1) == 0):
            raise ValueError(f"{name}: zero quaternion")
    # Hand-written rather than SciPy's Rotation.inv() * Rotation: that normalises
    # first and rejects NaN, and a missing prediction should give NaN, not an error.
    d = multiply(conjugate(a), b)
    return _out(2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0])))


def rotation_error_deg(q_est: np.ndarray, q_gt: np.ndarray) -> np.ndarray | np.float64:
    """Attitude error in degrees (the paper's Eq. 18), in [0, 180]."""
    return _out(np.rad2deg(rotation_error_rad(q_est, q_gt)))


def translation_error_m(t_est: np.ndarray, t_gt: np.ndarray) -> np.ndarray | np.float64:
    """Position error ``||t_est - t_gt||`` in metres (the paper's Eq. 17)."""
    a = _as_batch(t_est, 3, "t_est")
    b = _as_batch(t_gt, 3, "t_gt")
    return _out(np.linalg.norm(a - b, axis=-1))


def relative_translation_error(t_est: np.ndarray, t_gt: np.ndarray) -> np.ndarray | np.float64:
    """Position error relative to the true distance, ``||t_est - t_gt|| / ||t_gt||``."""
    b = _as_batch(t_gt, 3, "t_gt")
    dist = np.linalg.norm(b, axis=-1)
    if np.any(dist == 0):
        raise ValueError("t_gt: zero ground-truth translation (relative error undefined)")
    return _out(np.asarray(translation_error_m(t_est, b)) / dist)


def speed_scores_per_image(
    q_est: np.ndarray,
    r_est: np.ndarray,
    q_gt: np.ndarray,
    r_gt: np.ndarray,
    *,
    apply_thresholds: bool = False,
) -> np.ndarray | np.float64:
    """Per-image Kelvins score ``e_q [rad] + ||dr|| / ||r_gt||``.

    ``apply_thresholds=False``: SPEED (2019). ``True``: SPEED+ (2021), where each
    term is set to 0 when strictly below its threshold
    (:data:`SPEEDPLUS_ROT_THRESHOLD_DEG` on the rotation error in degrees,
    :data:`SPEEDPLUS_T_REL_THRESHOLD` on the relative translation error), each
    term on its own, as SLAB's code does.
    """
    e_deg = np.asarray(rotation_error_deg(q_est, q_gt))
    e_t = np.asarray(relative_translation_error(r_est, r_gt))
    e_q = np.deg2rad(e_deg)
    if apply_thresholds:
        e_q = np.where(e_deg < SPEEDPLUS_ROT_THRESHOLD_DEG, 0.0, e_q)
        e_t = np.where(e_t < SPEEDPLUS_T_REL_THRESHOLD, 0.0, e_t)
    return _out(e_q + e_t)


def speed_score(
    q_est: np.ndarray,
    r_est: np.ndarray,
    q_gt: np.ndarray,
    r_gt: np.ndarray,
    *,
    apply_thresholds: bool = False,
) -> float:
    """Mean Kelvins score over images: SPEED (2019) or, with ``apply_thresholds``,
    SPEED+ (2021). See :func:`speed_scores_per_image`."""
    s = np.atleast_1d(
        speed_scores_per_image(q_est, r_est, q_gt, r_gt, apply_thresholds=apply_thresholds)
    )
    if s.size == 0:
        raise ValueError("speed_score: no images")
    return float(np.mean(s))


def bbox_iou(box_a: np.ndarray, box_b: np.ndarray) -> np.ndarray | np.float64:
    """Intersection over union of boxes ``(N, 4)`` ``(x_min, y_min, x_max, y_max)``.

    Continuous pixel coordinates: area = (x_max - x_min) (y_max - y_min). Disjoint,
    zero-area and inverted boxes give 0, never NaN; NaN boxes (no detection) give NaN.
    """
    a = _as_batch(box_a, 4, "box_a")
    b = _as_batch(box_b, 4, "box_b")
    wa = np.clip(a[..., 2] - a[..., 0], 0.0, None)
    ha = np.clip(a[..., 3] - a[..., 1], 0.0, None)
    wb = np.clip(b[..., 2] - b[..., 0], 0.0, None)
    hb = np.clip(b[..., 3] - b[..., 1], 0.0, None)
    iw = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0.0, None)
    ih = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0.0, None)
    # An inverted box (x_max < x_min) has iw <= x_max - x_min < 0, so it overlaps nothing.
    inter = iw * ih
    union = wa * ha + wb * hb - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    nan = np.isnan(a).any(axis=-1) | np.isnan(b).any(axis=-1)
    return _out(np.where(nan, np.nan, iou))
