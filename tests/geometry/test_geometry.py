"""Geometry: cameras, quaternions, projection (hand-computed cases, OpenCV and SciPy
cross-checks, properties)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from satpose.errors import SatposeError
from satpose.geometry import (
    Camera,
    angle_between,
    backproject,
    bbox_of_points,
    canonical,
    conjugate,
    from_scipy,
    matrix_from_quat,
    multiply,
    normalize,
    pose_box,
    project_camera_points,
    project_points,
    quat_from_axis_angle,
    quat_from_matrix,
    random_quaternions,
    to_scipy,
    transform_points,
)
from satpose.tango import KEYPOINTS

SPEEDPLUS_DIST = [
    -0.22383016606510672,
    0.51409797089106379,
    -0.00066499611998340662,
    -0.00021404771667484594,
    -0.13124227429077406,
]

# --- strategies ---------------------------------------------------------------

unit_floats = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = st.tuples(unit_floats, unit_floats, unit_floats, unit_floats).filter(
    lambda q: np.linalg.norm(q) > 1e-3
)


@st.composite
def poses_in_view(draw):
    """A pose with Tango in front of the camera, its centre in the field of view."""
    q = np.array(draw(quaternions))
    z = draw(st.floats(3.0, 40.0))
    x = draw(st.floats(-0.25, 0.25)) * z
    y = draw(st.floats(-0.15, 0.15)) * z
    return q, np.array([x, y, z])


def assert_same_attitude(a, b, atol=1e-12):
    """a == b or a == -b (q and -q are one attitude)."""
    a, b = np.asarray(a), np.asarray(b)
    assert min(np.abs(a - b).max(), np.abs(a + b).max()) <= atol, (a, b)


def cv2_project(points, q, r, camera):
    # The rotation vector comes from SciPy: cv2.Rodrigues(R) loses digits near 180 deg.
    rvec = to_scipy(q).as_rotvec()
    uv, _ = cv2.projectPoints(points, rvec, r, camera.K, camera.dist_coeffs)
    return uv.reshape(-1, 2)


# --- cameras --------------------------------------------------------------------


def test_speed_camera_values():
    cam = Camera.speed()
    assert cam.fx == cam.fy == pytest.approx(3003.413, abs=1e-3)
    assert (cam.cx, cam.cy, cam.width, cam.height) == (960.0, 600.0, 1920, 1200)
    assert not cam.has_distortion
    assert cam.max_normalized_radius == math.inf


def test_speedplus_camera_values():
    cam = Camera.speedplus()
    np.testing.assert_array_equal(
        cam.K, [[2988.5795163815555, 0, 960], [0, 2988.3401159176124, 600], [0, 0, 1]]
    )
    np.testing.assert_array_equal(cam.dist_coeffs, SPEEDPLUS_DIST)
    # The radial model is one-to-one well beyond the image corner (r = 0.379).
    assert 1.5 < cam.max_normalized_radius < 1.8


def test_camera_rejects_bad_intrinsics():
    with pytest.raises(ValueError):
        Camera(-1.0, 1.0, 0, 0, 10, 10)
    with pytest.raises(ValueError):
        Camera(1.0, 1.0, 0, 0, 10, 10, (0.1, 0.2))
    # Any sequence is stored as a tuple of floats, so cameras compare by value.
    assert Camera(1.0, 1.0, 0, 0, 10, 10, np.zeros(5)) == Camera(1.0, 1.0, 0, 0, 10, 10)


def _published_camera_json() -> dict:
    return {
        "Nu": 1920,
        "Nv": 1200,
        "ppx": 5.86e-06,
        "ppy": 5.86e-06,
        "fx": 0.017513075965995915,
        "fy": 0.017511673079379192,
        "ccx": 960,
        "ccy": 600,
        "cameraMatrix": [
            [2988.5795163815555, 0, 960],
            [0, 2988.3401159176124, 600],
            [0, 0, 1],
        ],
        "distCoeffs": SPEEDPLUS_DIST,
    }


def test_from_json_reads_published_speedplus_file(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(_published_camera_json()))
    assert Camera.from_json(path) == Camera.speedplus()
    assert Camera.from_name(path) == Camera.speedplus()
    assert Camera.from_name("speedplus") == Camera.speedplus()


def test_from_json_without_matrix_uses_metric_focal_length(tmp_path):
    d = _published_camera_json()
    del d["cameraMatrix"]
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(d))
    cam = Camera.from_json(path)
    assert cam.fx == pytest.approx(2988.5795, abs=1e-3)  # metres / pixel pitch
    assert cam.fy == pytest.approx(2988.3401, abs=1e-3)
    assert (cam.cx, cam.cy) == (960.0, 600.0)


def test_to_json_dict_round_trips(tmp_path):
    cam = Camera.speedplus().scaled(768, 480)
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(cam.to_json_dict()))
    assert Camera.from_json(path) == cam


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("{not json", "cannot read"),
        ("[1, 2]", "JSON object"),
        ('{"Nu": 1920, "Nv": 1200}', "missing field"),
        ('{"Nu": 1920, "Nv": 1200, "cameraMatrix": [1, 2]}', "cannot reshape"),
    ],
)
def test_from_json_bad_files_name_the_file(tmp_path, text, reason):
    path = tmp_path / "camera.json"
    path.write_text(text)
    with pytest.raises(SatposeError, match=reason) as e:
        Camera.from_json(path)
    assert str(path) in str(e.value)


def test_from_json_missing_file(tmp_path):
    with pytest.raises(SatposeError, match="camera.json"):
        Camera.from_json(tmp_path / "camera.json")
    with pytest.raises(SatposeError, match="'speed', 'speedplus' or an existing camera.json"):
        Camera.from_name("speedplsu")


def test_scaled_camera():
    cam = Camera.speedplus().scaled(480, 400)  # ratios 1/4 and 1/3
    assert (cam.width, cam.height) == (480, 400)
    assert cam.fx == pytest.approx(2988.5795163815555 / 4)
    assert cam.cx == pytest.approx(240.0)
    assert cam.fy == pytest.approx(2988.3401159176124 / 3)
    assert cam.cy == pytest.approx(200.0)
    assert cam.dist == Camera.speedplus().dist
    # The same pose lands at the scaled pixel: u / 4, v / 3.
    q, r = np.array([0.3, -0.5, 0.2, 0.7]), np.array([0.4, -0.3, 8.0])
    uv_full = project_points(KEYPOINTS, q, r, Camera.speedplus())
    uv_small = project_points(KEYPOINTS, q, r, cam)
    np.testing.assert_allclose(uv_small, uv_full / [4.0, 3.0], atol=1e-9)


# --- projection: hand-computed ---------------------------------------------------


IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("camera", [Camera.speed(), Camera.speedplus()])
def test_point_on_optical_axis_lands_on_principal_point(camera):
    uv = project_points(np.zeros((1, 3)), IDENTITY, np.array([0.0, 0.0, 7.5]), camera)
    np.testing.assert_allclose(uv, [[camera.cx, camera.cy]], atol=1e-12)


def test_known_offset_lands_at_fx_x_over_z():
    cam = Camera.speed()
    uv = project_points(np.zeros((1, 3)), IDENTITY, np.array([1.0, -0.5, 10.0]), cam)
    np.testing.assert_allclose(uv, [[cam.fx * 0.1 + 960.0, cam.fy * -0.05 + 600.0]])


def test_rotation_maps_body_to_camera():
    # 90 deg about z: body +x goes to camera +y (down in the image).
    q = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    cam = Camera.speed()
    p = transform_points(np.array([[1.0, 0.0, 0.0]]), q, np.array([0.0, 0.0, 10.0]))
    np.testing.assert_allclose(p, [[0.0, 1.0, 10.0]], atol=1e-15)
    uv = project_points(np.array([[1.0, 0.0, 0.0]]), q, np.array([0.0, 0.0, 10.0]), cam)
    np.testing.assert_allclose(uv, [[960.0, 600.0 + cam.fy * 0.1]])


def test_shapes_and_broadcasting():
    q = random_quaternions(5, np.random.default_rng(1))
    r = np.tile([0.0, 0.0, 10.0], (5, 1))
    cam = Camera.speed()
    assert project_points(KEYPOINTS, q, r, cam).shape == (5, 11, 2)
    assert project_points(KEYPOINTS, q[0], r[0], cam).shape == (11, 2)
    one_q = project_points(KEYPOINTS, q[0], r, cam)  # one attitude, many positions
    assert one_q.shape == (5, 11, 2)
    np.testing.assert_allclose(one_q[3], project_points(KEYPOINTS, q[0], r[3], cam))
    with pytest.raises(ValueError):
        project_points(KEYPOINTS, q[:, :3], r, cam)


def test_points_behind_camera_are_nan_and_strict_raises():
    cam = Camera.speedplus()
    uv = project_points(KEYPOINTS, IDENTITY, np.array([0.0, 0.0, -5.0]), cam)
    assert np.isnan(uv).all()
    # Flipped (body z -> camera -z) with the origin 0.2 m ahead: the bottom face
    # (body z = 0) is in front, the top face and antennas are behind and must not show.
    q_flip = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x
    p = transform_points(KEYPOINTS, q_flip, np.array([0.0, 0.0, 0.2]))
    uv, valid = project_camera_points(p, Camera.speed())
    np.testing.assert_array_equal(valid, p[:, 2] > 1e-6)
    assert valid.any() and not valid.all()
    assert np.isnan(uv[~valid]).all() and np.isfinite(uv[valid]).all()
    with pytest.raises(ValueError, match="behind"):
        project_points(KEYPOINTS, q_flip, np.array([0.0, 0.0, 0.2]), cam, strict=True)


def test_far_off_axis_points_are_not_folded_into_the_image():
    cam = Camera.speedplus()
    p = np.array([[3.0, 0.0, 1.0], [0.2, 0.1, 1.0]])  # 72 deg off axis; in view
    uv, valid = project_camera_points(p, cam)
    np.testing.assert_array_equal(valid, [False, True])
    # OpenCV folds the first point back to the left half of the image.
    folded, _ = cv2.projectPoints(p[:1], np.zeros(3), np.zeros(3), cam.K, cam.dist_coeffs)
    assert folded[0, 0, 0] < cam.cx
    assert np.isnan(uv[0]).all()
    with pytest.raises(ValueError, match="off axis"):
        project_camera_points(p, cam, strict=True)
    # Without distortion the same point projects normally.
    uv0, valid0 = project_camera_points(p, Camera.speed())
    assert valid0.all() and uv0[0, 0] == pytest.approx(960 + 3 * Camera.speed().fx)


def test_bbox_of_points_ignores_nan(recwarn):
    uv = np.array([[[1.0, 5.0], [np.nan, np.nan], [4.0, 2.0]], [[np.nan, np.nan]] * 3])
    box = bbox_of_points(uv)
    np.testing.assert_array_equal(box[0], [1.0, 2.0, 4.0, 5.0])
    assert np.isnan(box[1]).all()  # nothing in view: no box, and no warning
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_pose_box_by_hand():
    """Two points 10 m ahead: their pixels' outer edges, clipped to the image; NaN for
    a pose behind the camera."""
    cam = Camera.speed()
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.0], [-50.0, 0.0, 0.0]])
    q, r = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 10.0])
    u1, v1 = cam.cx + cam.fx * 0.01, cam.cy + cam.fy * 0.02
    np.testing.assert_allclose(
        pose_box(pts[:2], q, r, cam), [cam.cx - 0.5, cam.cy - 0.5, u1 + 0.5, v1 + 0.5]
    )
    np.testing.assert_allclose(pose_box(pts, q, r, cam), [-0.5, cam.cy - 0.5, u1 + 0.5, v1 + 0.5])
    both = pose_box(pts[:2], np.stack([q, q]), np.stack([r, -r]), cam)
    assert np.isfinite(both[0]).all() and np.isnan(both[1]).all()


# --- projection: properties ------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(poses_in_view(), st.booleans())
def test_projection_matches_opencv(pose, distorted):
    q, r = pose
    cam = Camera.speedplus() if distorted else Camera.speed()
    ours = project_points(KEYPOINTS, q, r, cam)
    np.testing.assert_allclose(ours, cv2_project(KEYPOINTS, q, r, cam), rtol=0, atol=1e-6)


def test_batched_projection_matches_opencv_per_pose():
    rng = np.random.default_rng(7)
    q = random_quaternions(20, rng)
    r = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20), rng.uniform(4, 30, 20)])
    cam = Camera.speedplus()
    ours = project_points(KEYPOINTS, q, r, cam)
    for i in range(20):
        np.testing.assert_allclose(ours[i], cv2_project(KEYPOINTS, q[i], r[i], cam), atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.2, 0.2), st.floats(0.5, 50.0), st.booleans())
def test_backproject_inverts_projection(x, y, z, distorted):
    cam = Camera.speedplus() if distorted else Camera.speed()
    p = np.array([[x * z, y * z, z]])
    uv, valid = project_camera_points(p, cam)
    assert valid.all()
    back = backproject(uv, p[:, 2], cam)
    np.testing.assert_allclose(back, p, rtol=0, atol=1e-9 * z + 1e-12)


# --- quaternions -----------------------------------------------------------------


def test_matrix_from_quat_hand_computed():
    q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 2)
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    np.testing.assert_allclose(matrix_from_quat(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # Non-unit input is normalised first.
    np.testing.assert_allclose(matrix_from_quat(3 * q), matrix_from_quat(q), atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(quaternions)
def test_matrix_from_quat_agrees_with_scipy(q):
    q = np.array(q)
    np.testing.assert_allclose(matrix_from_quat(q), to_scipy(q).as_matrix(), atol=1e-12)
    assert_same_attitude(from_scipy(to_scipy(q)), normalize(q))


def test_scipy_boundary_is_scalar_first():
    q = np.array([0.5, 0.5, 0.5, 0.5])  # 120 deg about (1, 1, 1)
    assert to_scipy(q).as_quat() == pytest.approx([0.5, 0.5, 0.5, 0.5])
    q = np.array([math.cos(0.3), math.sin(0.3), 0.0, 0.0])
    np.testing.assert_allclose(to_scipy(q).as_rotvec(), [0.6, 0, 0], atol=1e-15)
    np.testing.assert_allclose(from_scipy(Rotation.from_rotvec([0.6, 0, 0])), q, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(quaternions, quaternions)
def test_multiply_composes_like_matrix_products(a, b):
    a, b = normalize(np.array(a)), normalize(np.array(b))
    np.testing.assert_allclose(
        matrix_from_quat(multiply(a, b)), matrix_from_quat(a) @ matrix_from_quat(b), atol=1e-12
    )
    np.testing.assert_allclose(multiply(a, conjugate(a)), [1, 0, 0, 0], atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(quaternions)
def test_quat_from_matrix_inverts_matrix_from_quat(q):
    q = np.array(q)
    back = quat_from_matrix(matrix_from_quat(q))
    assert back[0] >= 0
    assert_same_attitude(back, normalize(q))


def test_normalize_and_canonical():
    np.testing.assert_allclose(normalize([0.0, 3.0, 0.0, 4.0]), [0, 0.6, 0, 0.8])
    np.testing.assert_allclose(canonical([-2.0, 0.0, 0.0, 0.0]), [1, 0, 0, 0])
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0, 0, 1]):
        with pytest.raises(ValueError):
            normalize(bad)


def test_angle_between_hand_computed():
    qz90 = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 2)
    assert angle_between(IDENTITY, qz90) == pytest.approx(math.pi / 2)
    assert angle_between(IDENTITY, -IDENTITY) == 0.0
    assert angle_between(IDENTITY, [0.0, 1.0, 0.0, 0.0]) == pytest.approx(math.pi)


def test_random_quaternions_unit_and_uniform():
    n = 20_000
    q = random_quaternions(n, np.random.default_rng(0))
    assert q.shape == (n, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # Uniform on SO(3): each component has density (2/pi) sqrt(1 - c^2) on [-1, 1],
    # so E|c| = 4 / (3 pi), sd(|c|) = sqrt(1/4 - (4 / (3 pi))^2); allow 5 standard errors.
    mean_abs = 4 / (3 * math.pi)
    tol = 5 * math.sqrt(0.25 - mean_abs**2) / math.sqrt(n)
    np.testing.assert_allclose(np.abs(q).mean(axis=0), mean_abs, atol=tol)
    np.testing.assert_allclose(q.mean(axis=0), 0.0, atol=5 * 0.5 / math.sqrt(n))
    # The rotation angle has density (1 - cos t) / pi on [0, pi]: mean pi/2 + 2/pi,
    # variance pi^2/3 + 2 - mean^2.
    angle = angle_between(IDENTITY, q)
    mean_angle = math.pi / 2 + 2 / math.pi
    sd = math.sqrt(math.pi**2 / 3 + 2 - mean_angle**2)
    assert abs(angle.mean() - mean_angle) < 5 * sd / math.sqrt(n)
    # Not a fixed sequence: another generator gives other attitudes.
    assert not np.allclose(random_quaternions(3, np.random.default_rng(1)), q[:3])


def test_camera_dict_round_trip_is_exact() -> None:
    for cam in (Camera.speed(), Camera.speedplus().scaled(640, 400)):
        back = Camera.from_dict(cam.to_dict())
        assert back == cam
        assert back.K.tolist() == cam.K.tolist()
    with pytest.raises(KeyError):
        Camera.from_dict({"fx": 1.0})
