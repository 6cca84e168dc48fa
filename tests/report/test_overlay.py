"""Pose overlays: lines land where the projection says, clipping, poses behind the camera."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.geometry import Camera, project_points
from satpose.report.overlay import (
    EST_COLOUR,
    TRUE_COLOUR,
    Pose,
    clip_segment,
    draw_overlay,
    to_bgr,
)
from satpose.tango import KEYPOINTS

CAM = Camera.speed().scaled(320, 200)
Q_ID = np.array([1.0, 0.0, 0.0, 0.0])


def _near_colour(img: np.ndarray, uv: np.ndarray, colour, radius: int = 2) -> bool:
    u, v = int(round(uv[0])), int(round(uv[1]))
    patch = img[max(0, v - radius) : v + radius + 1, max(0, u - radius) : u + radius + 1]
    d = np.abs(patch.astype(int) - np.array(colour)).sum(axis=-1)
    return bool((d < 60).any())


def test_wireframe_is_drawn_at_projected_keypoints_in_each_pose_colour():
    img = np.zeros((200, 320), np.uint8)
    true = Pose(Q_ID, np.array([0.0, 0.0, 12.0]), np.array([100.0, 60.0, 220.0, 140.0]))
    est = Pose(Q_ID, np.array([1.5, 0.5, 12.0]))
    out = draw_overlay(img, CAM, true, est)
    assert out.shape == (200, 320, 3) and out.dtype == np.uint8
    assert img.max() == 0  # the input is not modified
    for pose, colour in ((true, TRUE_COLOUR), (est, EST_COLOUR)):
        uv = project_points(KEYPOINTS[:8], pose.q, pose.r, CAM)
        hits = sum(_near_colour(out, p, colour) for p in uv)
        assert hits >= 6, (colour, hits)  # corners may be overdrawn by the other pose
    # the true box's corner carries the true colour; far from everything stays black
    assert _near_colour(out, (220.0, 140.0), TRUE_COLOUR, radius=1)
    assert out[195, 5].sum() == 0


def test_pose_behind_camera_draws_nothing_and_does_not_fail():
    img = np.zeros((200, 320, 3), np.uint8)
    out = draw_overlay(img, CAM, Pose(Q_ID, np.array([0.0, 0.0, -5.0])), None)
    # only the legend ("true") in the top-left corner is drawn
    assert out[40:, :].max() == 0


def test_image_of_another_size_rescales_the_camera():
    # the same pose on a 2x image lands at twice the pixel coordinates
    pose = Pose(Q_ID, np.array([0.3, -0.2, 10.0]))
    big = draw_overlay(np.zeros((400, 640), np.uint8), CAM, pose, None)
    uv = project_points(KEYPOINTS[:4], pose.q, pose.r, CAM) * 2
    assert sum(_near_colour(big, p, TRUE_COLOUR) for p in uv) == 4


def test_clip_segment_hand_cases():
    a, b = clip_segment(np.array([-10.0, 5.0]), np.array([30.0, 5.0]), 20, 10, margin=0)
    np.testing.assert_allclose(a, [0.0, 5.0])
    np.testing.assert_allclose(b, [19.0, 5.0])
    assert clip_segment(np.array([-10.0, -10.0]), np.array([-1.0, -5.0]), 20, 10) is None
    assert clip_segment(np.array([np.nan, 0.0]), np.array([1.0, 1.0]), 20, 10) is None
    huge = clip_segment(np.array([5.0, 5.0]), np.array([5.0e12, 5.0]), 20, 10, margin=0)
    np.testing.assert_allclose(huge[1], [19.0, 5.0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=4, max_size=4))
def test_clipped_segment_lies_inside_and_on_the_line(c):
    p0, p1 = np.array(c[:2]), np.array(c[2:])
    seg = clip_segment(p0, p1, 50, 40, margin=0)
    if seg is None:
        return
    for p in seg:
        assert -1e-6 <= p[0] <= 49 + 1e-6 and -1e-6 <= p[1] <= 39 + 1e-6
        d = p1 - p0
        cross = d[0] * (p[1] - p0[1]) - d[1] * (p[0] - p0[0])
        assert abs(cross) <= 1e-6 * max(1.0, np.abs(d).max() ** 2)


def test_to_bgr_accepts_float_and_bgra():
    assert to_bgr(np.ones((4, 5))).max() == 255
    assert to_bgr(np.zeros((4, 5, 4), np.uint8)).shape == (4, 5, 3)


def test_the_spacecraft_s_own_wireframe_is_drawn():
    from satpose.spacecraft import Spacecraft, builtin

    t = builtin("tango")
    # a square of 4 keypoints 1 m across, with one edge: only that edge is drawn
    square = np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]])
    sc = Spacecraft("square", square, np.zeros(3), 0.7, 0.8, edges=((0, 1),))
    pose = Pose(Q_ID, np.array([0.0, 0.0, 12.0]))
    blank = np.zeros((200, 320), np.uint8)
    out = draw_overlay(blank, CAM, pose, None, spacecraft=sc)
    uv = project_points(square, pose.q, pose.r, CAM)
    assert _near_colour(out, (uv[0] + uv[1]) / 2, TRUE_COLOUR, radius=1)  # the edge
    # no edge 3-0 (the body axes point the other way, to +x, +y, +z)
    assert not _near_colour(out, (uv[3] + uv[0]) / 2, TRUE_COLOUR, radius=1)
    # Tango's wireframe is the default, as before the spacecraft travelled
    np.testing.assert_array_equal(
        draw_overlay(blank, CAM, pose, None), draw_overlay(blank, CAM, pose, None, spacecraft=t)
    )
    # without edges its keypoints are drawn as dots
    no_edges = Spacecraft("dots", square, np.zeros(3), 0.7, 0.8)
    dots = draw_overlay(blank, CAM, pose, None, spacecraft=no_edges)
    assert all(_near_colour(dots, p, TRUE_COLOUR, radius=1) for p in uv)
    assert not _near_colour(dots, (uv[3] + uv[0]) / 2, TRUE_COLOUR, radius=1)
