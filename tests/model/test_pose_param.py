"""The crop-relative translation / allocentric rotation parameterisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.geometry import (
    Camera,
    angle_between,
    backproject,
    matrix_from_quat,
    project_points,
    random_quaternions,
)
from satpose.geometry.crop import CropTransform, crop_window
from satpose.model.pose_param import (
    decode_pose,
    egocentric_to_allocentric,
    encode_pose,
    ray_quaternion,
)
from satpose.tango import KEYPOINTS

CAMERAS = {"speed": Camera.speed(), "speedplus": Camera.speedplus()}


def _random_case(rng: np.random.Generator, camera: Camera, n: int):
    q = random_quaternions(n, rng)
    uv = np.stack(
        [rng.uniform(-100, camera.width + 100, n), rng.uniform(-100, camera.height + 100, n)], -1
    )
    r = backproject(uv, rng.uniform(3.0, 40.0, n), camera)
    crops = []
    for u, v in uv:
        half = rng.uniform(10, 400)
        box = np.array([u - half, v - 0.7 * half, u + 1.3 * half, v + half])
        crops.append(crop_window(box, (160, 128), jitter=(0.3, 0.5), rng=rng))
    return q, r, crops


@pytest.mark.parametrize("name", ["speed", "speedplus"])
def test_round_trip_random_poses_and_crops(name: str) -> None:
    camera = CAMERAS[name]
    rng = np.random.default_rng(7)
    q, r, crops = _random_case(rng, camera, 300)
    t, qp = encode_pose(q, r, crops, camera)
    q2, r2 = decode_pose(t, qp, crops, camera)
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-9)
    assert angle_between(q, q2).max() < 1e-9
    assert np.all(qp[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(qp, axis=1), 1.0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    name=st.sampled_from(["speed", "speedplus"]),
    out=st.sampled_from([(128, 128), (160, 128), (256, 160)]),
    scale=st.floats(1.0, 2.0),
)
def test_round_trip_property(seed: int, name: str, out: tuple[int, int], scale: float) -> None:
    camera = CAMERAS[name]
    rng = np.random.default_rng(seed)
    q, r, _ = _random_case(rng, camera, 1)
    box = np.concatenate(
        [
            project_points(KEYPOINTS, q[0], r[0], camera).min(0),
            project_points(KEYPOINTS, q[0], r[0], camera).max(0),
        ]
    )
    crop = crop_window(box, out, scale=scale, jitter=(0.2, 0.3), rng=rng)
    t, qp = encode_pose(q, r, crop, camera)
    q2, r2 = decode_pose(t, qp, crop, camera)
    np.testing.assert_allclose(r2, r, atol=1e-9 * max(1.0, float(np.linalg.norm(r))))
    assert angle_between(q, q2)[0] < 1e-9


def test_hand_computed_translation() -> None:
    """SPEED camera, origin on the optical axis at 10 m, crop centred on it."""
    camera = Camera.speed()
    r = np.array([[0.0, 0.0, 10.0]])
    crop = crop_window(np.array([900.0, 540.0, 1020.0, 660.0]), (128, 128), scale=1.0)
    assert np.allclose(crop.center, [960.0, 600.0])
    t, qp = encode_pose(np.array([[1.0, 0, 0, 0]]), r, crop, camera)
    np.testing.assert_allclose(t[0, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(t[0, 2], np.log(10.0 * 120.0 / camera.fx), atol=1e-12)
    # on the optical axis the allocentric and egocentric attitudes agree
    np.testing.assert_allclose(qp[0], [1.0, 0, 0, 0], atol=1e-12)
    # 60 px right of the crop centre in a 120 px crop: du = 0.5
    r2 = backproject(np.array([[1020.0, 600.0]]), np.array([10.0]), camera)
    t2, _ = encode_pose(np.array([[1.0, 0, 0, 0]]), r2, crop, camera)
    np.testing.assert_allclose(t2[0], [0.5, 0.0, t[0, 2]], atol=1e-12)


def test_invariant_to_crop_place_and_scale() -> None:
    """The same view seen through half the focal length at half the distance, or
    in the image resized to half (camera and crop box scaled alike), gives the
    same t_param."""
    camera = Camera.speed()
    rng = np.random.default_rng(3)
    q, r, _ = _random_case(rng, camera, 1)
    box = np.array([800.0, 500.0, 900.0, 580.0])
    crop = crop_window(box, (128, 128))
    t, _ = encode_pose(q, r, crop, camera)
    # the same object twice as close to a camera with half the focal length: same
    # image, so same parameters
    half = Camera(camera.fx / 2, camera.fy / 2, camera.cx, camera.cy, camera.width, camera.height)
    uv = project_points(np.zeros((1, 3)), q[0], r[0], camera)[0]
    r_half = backproject(uv, np.array(r[0, 2] / 2), half)
    t_half, _ = encode_pose(q, r_half[None], crop, half)
    np.testing.assert_allclose(t_half, t, atol=1e-12)
    small = camera.scaled(camera.width // 2, camera.height // 2)
    t_small, _ = encode_pose(q, r, crop_window(box / 2, (128, 128)), small)
    np.testing.assert_allclose(t_small, t, atol=1e-12)


def test_same_allocentric_attitude_across_image_gives_same_q_param() -> None:
    camera = Camera.speedplus()
    rng = np.random.default_rng(11)
    q_allo = random_quaternions(1, rng)
    uvs = np.array([[960.0, 600.0], [100.0, 80.0], [1800.0, 1100.0], [300.0, 1000.0]])
    r = backproject(uvs, np.full(4, 12.0), camera)
    q_ego = np.stack(
        [
            # q = q_ray(r) * q_allo, built independently of pose_param via matrices
            _quat_of(matrix_from_quat(ray_quaternion(ri[None])[0]) @ matrix_from_quat(q_allo[0]))
            for ri in r
        ]
    )
    _, qp = encode_pose(q_ego, r, CropTransform(0, 0, 200, 200, 128, 128), camera)
    for i in range(4):
        assert angle_between(qp[i], q_allo[0]) < 1e-9
    # while the egocentric attitudes differ by the ray angles
    assert angle_between(q_ego[0], q_ego[1]) > 0.1


def _quat_of(R: np.ndarray) -> np.ndarray:
    from satpose.geometry import quat_from_matrix

    return quat_from_matrix(R)


def test_ray_quaternion_maps_axis_to_ray() -> None:
    rng = np.random.default_rng(0)
    r = rng.normal(size=(50, 3)) + np.array([0, 0, 3.0])
    R = matrix_from_quat(ray_quaternion(r))
    d = r / np.linalg.norm(r, axis=1, keepdims=True)
    np.testing.assert_allclose(R[:, :, 2], d, atol=1e-12)
    # on-axis object: identity
    np.testing.assert_allclose(ray_quaternion(np.array([[0, 0, 5.0]]))[0], [1, 0, 0, 0])


def test_allocentric_is_canonical_and_sign_free() -> None:
    rng = np.random.default_rng(1)
    q = random_quaternions(20, rng)
    r = rng.normal(size=(20, 3)) + np.array([0, 0, 10.0])
    np.testing.assert_allclose(egocentric_to_allocentric(q, r), egocentric_to_allocentric(-q, r))


def test_bad_inputs() -> None:
    camera = Camera.speed()
    crop = CropTransform(0, 0, 100, 100, 64, 64)
    with pytest.raises(ValueError, match="behind"):
        encode_pose(np.array([[1.0, 0, 0, 0]]), np.array([[0, 0, -1.0]]), crop, camera)
    with pytest.raises(ValueError, match="crops"):
        encode_pose(
            np.tile([1.0, 0, 0, 0], (3, 1)), np.tile([0, 0, 5.0], (3, 1)), [crop, crop], camera
        )


def test_crop_array_forms_agree() -> None:
    camera = Camera.speed()
    rng = np.random.default_rng(5)
    q, r, crops = _random_case(rng, camera, 4)
    a = encode_pose(q, r, crops, camera)
    b = encode_pose(q, r, np.stack([c.as_array() for c in crops]), camera)
    np.testing.assert_array_equal(a[0], b[0])
    assert CropTransform.from_array(crops[0].as_array()) == crops[0]
    full = CropTransform.full_image(1920, 1200, 160, 100)
    assert (full.x0, full.y0, full.width, full.height) == (0.0, 0.0, 1920.0, 1200.0)


def _warp(angle_deg: float, zoom: float, shift: np.ndarray, side: int) -> np.ndarray:
    import cv2

    c = (side - 1) / 2.0
    m = cv2.getRotationMatrix2D((c, c), angle_deg, zoom)
    m[:, 2] += shift
    return m


def _warped_keypoint_error(q, r, crop, camera, m, side) -> np.ndarray:
    """Pixel distances (crop px) between the keypoints warped with the image and the
    keypoints of the pose decoded from the warped targets."""
    from satpose.model.pose_param import warp_targets

    kp = crop.to_crop(project_points(KEYPOINTS, q, r, camera))
    kp_warped = kp @ m[:, :2].T + m[:, 2]
    t, qp = encode_pose(q, r, crop, camera)
    t2, q2 = warp_targets(t[0], qp[0], m, side)
    qd, rd = decode_pose(t2[None], q2[None], crop, camera)
    kp_pose = crop.to_crop(project_points(KEYPOINTS, qd[0], rd[0], camera))
    return np.linalg.norm(kp_pose - kp_warped, axis=1)


def test_warp_targets_exact_on_the_optical_axis() -> None:
    # a crop centred on the principal point, the body origin on the axis: a turn of
    # the crop is a roll of the camera, so the warped targets decode to exactly the
    # warped keypoints (no zoom: a zoom is exact only for a flat object)
    camera = Camera.speed()
    centre = np.array([camera.cx, camera.cy])
    crop = CropTransform(*(centre - 249.5), 500.0, 500.0, 160, 160)
    r = np.array([[0.0, 0.0, 12.0]])
    for q in random_quaternions(5, np.random.default_rng(3)):
        for angle in (-170.0, -30.0, 90.0, 135.0):
            e = _warped_keypoint_error(q[None], r, crop, camera, _warp(angle, 1.0, 0, 160), 160)
            assert e.max() < 1e-6, (angle, e.max())


def test_warp_targets_hand_computed() -> None:
    from satpose.model.pose_param import warp_targets

    # a quarter turn (cv2's angle 90: counter-clockwise on screen) and a zoom of 2 about
    # the centre of a 101-px crop: offset (0.1, 0) -> (0, -0.2), log_s - log 2, and the
    # attitude turned by -90 deg about the optical axis
    m = _warp(90.0, 2.0, np.zeros(2), 101)
    t2, q2 = warp_targets(np.array([0.1, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), m, 101)
    np.testing.assert_allclose(t2, [0.0, -0.2, 1.0 - np.log(2.0)], atol=1e-12)
    h = np.sqrt(0.5)
    np.testing.assert_allclose(q2, [h, 0.0, 0.0, -h], atol=1e-12)


def _warp_case(rng: np.random.Generator, camera: Camera):
    """A view anywhere in the image, its crop and a crop-training warp (any angle, 10 %
    zoom, 6 % shift)."""
    q = random_quaternions(1, rng)
    uv = np.array([[rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9)]]) * camera.size
    r = backproject(uv, rng.uniform(4.0, 30.0, 1), camera)
    pts = project_points(KEYPOINTS, q[0], r[0], camera)
    crop = crop_window(np.r_[pts.min(0), pts.max(0)], (160, 160), jitter=(0.1, 0.1), rng=rng)
    zoom, shift = np.exp(rng.uniform(-0.1, 0.1)), rng.uniform(-9.6, 9.6, 2)
    return q, r, crop, _warp(rng.uniform(-180, 180), zoom, shift, 160)


@pytest.mark.parametrize("name", ["speed", "speedplus"])
def test_warp_targets_follow_the_warped_keypoints(name: str) -> None:
    # a 2-D turn of an off-centre view is no rigid view: the pose of the turned targets
    # puts the keypoints near, not on, their warped pixels; refined on them (what crop
    # training uses) nearer still
    from satpose.training.crop_data import warped_pose_targets

    camera = CAMERAS[name]
    rng = np.random.default_rng(11)
    turned, refined = [], []
    for _ in range(200):
        q, r, crop, m = _warp_case(rng, camera)
        turned.append(_warped_keypoint_error(q, r, crop, camera, m, 160).max())
        kp = crop.to_crop(project_points(KEYPOINTS, q[0], r[0], camera)) @ m[:, :2].T + m[:, 2]
        t, qp = encode_pose(q, r, crop, camera)
        t2, q2 = warped_pose_targets(t[0], qp[0], m, kp, crop, camera, KEYPOINTS)
        qd, rd = decode_pose(t2[None], q2[None], crop, camera)
        pose_kp = crop.to_crop(project_points(KEYPOINTS, qd[0], rd[0], camera))
        refined.append(np.linalg.norm(pose_kp - kp, axis=1).max())
        # least squares: never a worse RMS than its start
        start = _warped_keypoint_error(q, r, crop, camera, m, 160)
        rms = np.sqrt(np.mean(np.sum((pose_kp - kp) ** 2, axis=1)))
        assert rms <= np.sqrt(np.mean(start**2)) + 1e-9
    turned, refined = np.array(turned), np.array(refined)
    assert np.median(refined) < 0.8 * np.median(turned)
    assert np.percentile(refined, 90) < 2.0 and refined.max() < 6.0, refined.max()
