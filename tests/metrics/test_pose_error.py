"""Pose metrics: hand-computed errors, scores and IoU, and their properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.geometry import multiply, quat_from_axis_angle, random_quaternions, to_scipy
from satpose.metrics import (
    SPEEDPLUS_ROT_THRESHOLD_DEG,
    SPEEDPLUS_T_REL_THRESHOLD,
    bbox_iou,
    relative_translation_error,
    rotation_error_deg,
    rotation_error_rad,
    speed_score,
    speed_scores_per_image,
    translation_error_m,
)

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])

unit_floats = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = st.tuples(unit_floats, unit_floats, unit_floats, unit_floats).filter(
    lambda q: np.linalg.norm(q) > 1e-3
)


def rot(axis, deg):
    return quat_from_axis_angle(np.asarray(axis, dtype=np.float64), math.radians(deg))


# --- rotation error: hand-computed -----------------------------------------------


def test_rotation_error_hand_computed():
    assert rotation_error_deg(IDENTITY, rot(Z, 90)) == pytest.approx(90.0, abs=1e-12)
    assert rotation_error_rad(IDENTITY, rot(Z, 90)) == pytest.approx(math.pi / 2, abs=1e-15)
    assert rotation_error_deg(IDENTITY, [0.0, 0.0, 0.0, 1.0]) == 180.0
    assert rotation_error_deg(IDENTITY, -IDENTITY) == 0.0
    # 350 deg about z is 10 deg the short way round.
    assert rotation_error_deg(IDENTITY, rot(Z, 350)) == pytest.approx(10.0, abs=1e-12)
    # The error of a relative rotation does not depend on the common part.
    base = rot([1.0, 2.0, 3.0], 123.0)
    assert rotation_error_deg(base, multiply(base, rot([0, 1, 0], 7))) == pytest.approx(7.0)


def test_rotation_error_accepts_non_unit_quaternions():
    assert rotation_error_deg(5 * IDENTITY, 0.01 * rot(Z, 30)) == pytest.approx(30.0, abs=1e-12)


def test_rotation_error_is_accurate_near_zero_and_180():
    tiny = 1e-8  # radians, 6e-7 deg
    q = rot([1.0, 1.0, 0.0], math.degrees(tiny))
    # The plain arccos form rounds this to exactly zero...
    assert 2 * np.arccos(min(1.0, abs(float(np.dot(IDENTITY, q))))) == 0.0
    # ...the atan2 form keeps it to full precision.
    assert rotation_error_rad(IDENTITY, q) == pytest.approx(tiny, rel=1e-9)
    near_half_turn = rot([0.0, 0.0, 1.0], 180.0 - math.degrees(tiny))
    assert rotation_error_rad(IDENTITY, near_half_turn) == pytest.approx(math.pi - tiny, abs=1e-15)
    assert rotation_error_deg(IDENTITY, IDENTITY) == 0.0


def test_rotation_error_shapes():
    q = random_quaternions(6, np.random.default_rng(0))
    single = rotation_error_deg(q[0], q[5])
    assert isinstance(single, float) and np.ndim(single) == 0
    batch = rotation_error_deg(q, q[::-1])
    assert batch.shape == (6,)
    assert batch[0] == pytest.approx(single)
    broadcast = rotation_error_deg(q, IDENTITY)  # many estimates against one truth
    assert broadcast.shape == (6,)
    assert broadcast[2] == pytest.approx(rotation_error_deg(q[2], IDENTITY))
    with pytest.raises(ValueError, match="q_est"):
        rotation_error_deg(q[:, :3], q)


def test_rotation_error_bad_values():
    with pytest.raises(ValueError, match="zero quaternion"):
        rotation_error_deg([0.0, 0.0, 0.0, 0.0], IDENTITY)
    out = rotation_error_deg([[np.nan, 0, 0, 1], [1, 0, 0, 0]], IDENTITY)
    assert np.isnan(out[0]) and out[1] == 0.0  # a missing prediction stays visible


# --- rotation error: properties ----------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(quaternions, quaternions)
def test_rotation_error_properties(a, b):
    a, b = np.array(a), np.array(b)
    e = rotation_error_deg(a, b)
    assert 0.0 <= e <= 180.0
    assert rotation_error_deg(b, a) == pytest.approx(e, abs=1e-9)  # symmetric
    assert rotation_error_deg(-a, b) == pytest.approx(e, abs=1e-9)  # q and -q
    assert rotation_error_deg(a, -b) == pytest.approx(e, abs=1e-9)
    assert rotation_error_deg(3.7 * a, 0.2 * b) == pytest.approx(e, abs=1e-9)  # scale-free
    # Same angle as SciPy's geodesic distance, through the one scalar-last boundary.
    ref = np.degrees((to_scipy(a).inv() * to_scipy(b)).magnitude())
    assert e == pytest.approx(ref, abs=1e-6)
    # And as the paper's formula 2 arccos |<a, b>| on unit quaternions.
    dot = abs(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    assert e == pytest.approx(np.degrees(2 * np.arccos(min(dot, 1.0))), abs=1e-5)


@settings(max_examples=100, deadline=None)
@given(quaternions, st.tuples(unit_floats, unit_floats, unit_floats), st.floats(1e-9, 1e-4))
def test_near_identical_quaternions_give_small_positive_error(q, axis, angle):
    if np.linalg.norm(axis) < 1e-3:
        axis = (1.0, 0.0, 0.0)
    q = np.array(q)
    q2 = multiply(q, quat_from_axis_angle(np.array(axis), angle))
    e = rotation_error_rad(q, q2)
    assert np.isfinite(e) and e > 0
    assert e == pytest.approx(angle, rel=1e-6, abs=1e-15)


# --- translation -------------------------------------------------------------------


def test_translation_errors_hand_computed():
    t_gt = np.array([0.0, 0.0, 10.0])
    t_est = t_gt + [3.0, 4.0, 0.0]
    assert translation_error_m(t_est, t_gt) == 5.0
    assert relative_translation_error(t_est, t_gt) == 0.5
    batch = relative_translation_error([t_est, t_gt], [t_gt, [0.0, 6.0, 8.0]])
    np.testing.assert_allclose(batch, [0.5, math.sqrt(36 + 4) / 10])
    with pytest.raises(ValueError, match="zero ground-truth"):
        relative_translation_error(t_est, np.zeros(3))


# --- SPEED and SPEED+ scores ---------------------------------------------------------


def test_speed_score_hand_computed():
    t_gt = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 20.0]])
    t_est = t_gt + [[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]
    q_gt = np.array([IDENTITY, IDENTITY])
    q_est = np.array([rot(Z, 90), IDENTITY])
    per = speed_scores_per_image(q_est, t_est, q_gt, t_gt)
    np.testing.assert_allclose(per, [math.pi / 2 + 0.5, 0.0])
    assert speed_score(q_est, t_est, q_gt, t_gt) == pytest.approx((math.pi / 2 + 0.5) / 2)
    # Large errors are far above both thresholds: SPEED+ gives the same.
    assert speed_score(q_est, t_est, q_gt, t_gt, apply_thresholds=True) == pytest.approx(
        (math.pi / 2 + 0.5) / 2
    )


def test_speedplus_thresholds_zero_each_term_below_and_not_above():
    assert SPEEDPLUS_ROT_THRESHOLD_DEG == 0.169 and SPEEDPLUS_T_REL_THRESHOLD == 2.173e-3
    t_gt = np.array([0.0, 0.0, 10.0])
    below_t = t_gt + [0.0, 0.02172, 0.0]  # 2.172e-3 relative
    above_t = t_gt + [0.0, 0.02174, 0.0]  # 2.174e-3 relative
    below_q, above_q = rot(Z, 0.1689), rot(Z, 0.1691)

    def plus(q, t):
        return speed_scores_per_image(q, t, IDENTITY, t_gt, apply_thresholds=True)

    assert plus(below_q, below_t) == 0.0
    assert plus(above_q, below_t) == pytest.approx(math.radians(0.1691))
    assert plus(below_q, above_t) == pytest.approx(2.174e-3)
    assert plus(above_q, above_t) == pytest.approx(math.radians(0.1691) + 2.174e-3)
    # SPEED 2019 never zeroes.
    assert speed_scores_per_image(below_q, below_t, IDENTITY, t_gt) == pytest.approx(
        math.radians(0.1689) + 2.172e-3
    )
    # Exactly at the threshold is not below it (SLAB: `err < threshold`).
    at_t = t_gt + [0.0, 0.02173, 0.0]
    assert relative_translation_error(at_t, t_gt) == 2.173e-3
    assert plus(IDENTITY, at_t) == 2.173e-3


def test_speed_score_needs_images():
    with pytest.raises(ValueError, match="no images"):
        speed_score(np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)))


# --- IoU ---------------------------------------------------------------------------


def test_bbox_iou_hand_computed():
    a = np.array(
        [
            [0, 0, 10, 10],
            [0, 0, 10, 10],
            [0, 0, 10, 10],
            [0, 0, 10, 10],
            [0, 0, 10, 10],
            [3, 3, 3, 3],
            [5, 5, 2, 2],
        ],
        dtype=float,
    )
    b = np.array(
        [
            [5, 0, 15, 10],  # half overlap: 50 / 150
            [0, 0, 10, 10],  # identical
            [2, 2, 4, 4],  # contained: 4 / 100
            [10, 0, 20, 10],  # touching edge
            [20, 20, 30, 30],  # disjoint
            [3, 3, 3, 3],  # two zero-area boxes
            [0, 0, 10, 10],  # inverted box
        ],
        dtype=float,
    )
    iou = bbox_iou(a, b)
    assert iou.shape == (7,)
    np.testing.assert_allclose(iou, [1 / 3, 1.0, 0.04, 0.0, 0.0, 0.0, 0.0])
    assert not np.isnan(iou).any()
    np.testing.assert_allclose(bbox_iou(b, a), iou)  # symmetric
    assert bbox_iou(a[0], b[0]) == pytest.approx(1 / 3)
    assert np.ndim(bbox_iou(a[0], b[0])) == 0
    assert np.isnan(bbox_iou([np.nan] * 4, a[0]))  # no detection
