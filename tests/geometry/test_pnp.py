"""PnP: random poses recovered from projected Tango keypoints, with and without the
SPEED+ distortion; failures (too few keypoints, degenerate sets) are results, not errors."""

from __future__ import annotations

import numpy as np
import pytest

from satpose.geometry import Camera, angle_between, project_points, random_quaternions
from satpose.geometry.pnp import solve_pnp
from satpose.tango import KEYPOINTS


def _random_poses(n: int, rng: np.random.Generator, camera: Camera, dist=(3.0, 12.0)):
    q = random_quaternions(n, rng)
    z = rng.uniform(*dist, n)
    # body origin near the optical axis, well inside the frame
    x = rng.uniform(-0.15, 0.15, n) * z * camera.width / camera.fx
    y = rng.uniform(-0.15, 0.15, n) * z * camera.height / camera.fy
    return q, np.stack([x, y, z], 1)


@pytest.mark.parametrize("camera", [Camera.speed(), Camera.speedplus()], ids=["speed", "speedplus"])
def test_recovers_random_poses_at_0p1_px_noise(camera: Camera) -> None:
    """Within 0.05 deg and 1 mm at 3-5 m (depth error grows as distance squared: at
    12 m the same noise moves the pose by a few mm, checked as a relative error)."""
    rng = np.random.default_rng(0)
    q, r = _random_poses(40, rng, camera, dist=(3.0, 5.0))
    for qi, ri in zip(q, r, strict=True):
        uv = project_points(KEYPOINTS, qi, ri, camera)
        uv = uv + rng.normal(0.0, 0.1, uv.shape)
        res = solve_pnp(uv, KEYPOINTS, camera)
        assert res.ok, res.reason
        assert float(angle_between(res.q, qi)) < np.radians(0.05)
        assert np.linalg.norm(res.r - ri) < 1e-3
        assert res.reproj_px < 0.3
        assert res.inliers.all()


def test_far_poses_relative_translation_error() -> None:
    cam = Camera.speed()
    rng = np.random.default_rng(5)
    q, r = _random_poses(20, rng, cam, dist=(10.0, 40.0))
    for qi, ri in zip(q, r, strict=True):
        uv = project_points(KEYPOINTS, qi, ri, cam) + rng.normal(0.0, 0.1, (11, 2))
        res = solve_pnp(uv, KEYPOINTS, cam)
        assert res.ok and np.linalg.norm(res.r - ri) / np.linalg.norm(ri) < 2e-3
        assert float(angle_between(res.q, qi)) < np.radians(0.5)


def test_exact_keypoints_give_the_exact_pose() -> None:
    cam = Camera.speedplus()
    q, r = _random_poses(5, np.random.default_rng(1), cam)
    for qi, ri in zip(q, r, strict=True):
        res = solve_pnp(project_points(KEYPOINTS, qi, ri, cam), KEYPOINTS, cam)
        assert float(angle_between(res.q, qi)) < 1e-6
        assert np.allclose(res.r, ri, atol=1e-6)


def test_one_gross_outlier_is_rejected() -> None:
    cam = Camera.speed()
    rng = np.random.default_rng(2)
    q, r = _random_poses(10, rng, cam)
    for qi, ri in zip(q, r, strict=True):
        uv = project_points(KEYPOINTS, qi, ri, cam)
        uv[3] += [60.0, -45.0]
        res = solve_pnp(uv, KEYPOINTS, cam)
        assert res.ok and not res.inliers[3] and res.inliers.sum() == 10
        assert float(angle_between(res.q, qi)) < 1e-5


def test_keypoints_near_the_threshold_are_left_out_of_the_final_fit() -> None:
    """Two keypoints off by 0.9 of the inlier threshold are inliers, but the pose is
    refitted on the exact ones: it is exact, where a fit on all inliers is not."""
    from satpose.geometry.pnp import REFIT_FRACTION

    cam = Camera.speed()
    rng = np.random.default_rng(6)
    q, r = _random_poses(10, rng, cam)
    assert REFIT_FRACTION < 0.9
    for qi, ri in zip(q, r, strict=True):
        uv = project_points(KEYPOINTS, qi, ri, cam)
        uv[[2, 9]] += 0.9 * 8.0 * np.array([[0.6, 0.8], [-0.8, 0.6]])
        res = solve_pnp(uv, KEYPOINTS, cam, ransac_px=8.0)
        assert res.ok and res.inliers.all()  # still inliers of the threshold
        assert float(angle_between(res.q, qi)) < 1e-6
        assert np.allclose(res.r, ri, atol=1e-6)


def test_prior_wins_when_ransac_candidates_are_worse() -> None:
    cam = Camera.speed()
    q, r = _random_poses(1, np.random.default_rng(3), cam)
    uv = project_points(KEYPOINTS, q[0], r[0], cam)
    res = solve_pnp(uv, KEYPOINTS, cam, prior=(q[0], r[0] + [0.05, 0.0, 0.3]))
    assert res.ok and float(angle_between(res.q, q[0])) < 1e-6


def test_too_few_confident_keypoints_is_a_failure_with_a_reason() -> None:
    cam = Camera.speed()
    q, r = _random_poses(1, np.random.default_rng(4), cam)
    uv = project_points(KEYPOINTS, q[0], r[0], cam)
    conf = np.zeros(11)
    conf[:3] = 1.0
    res = solve_pnp(uv, KEYPOINTS, cam, confidence=conf, min_confidence=0.5)
    assert not res.ok and "fewer than 4" in res.reason
    assert np.isnan(res.q).all() and np.isnan(res.r).all() and not res.inliers.any()
    uv[:8] = np.nan
    assert not solve_pnp(uv, KEYPOINTS, cam).ok


def test_degenerate_keypoints_fail_without_raising() -> None:
    cam = Camera.speed()
    uv = np.full((11, 2), 500.0)
    res = solve_pnp(uv, KEYPOINTS, cam)
    assert not res.ok and res.reason


def test_min_inliers_refuses_poses_fitted_to_too_few_keypoints() -> None:
    cam = Camera.speed()
    q, r = _random_poses(1, np.random.default_rng(6), cam)
    uv = project_points(KEYPOINTS, q[0], r[0], cam)
    conf = np.zeros(11)
    conf[:5] = 1.0  # five exact keypoints: a pose at the default minimum of 4 ...
    assert solve_pnp(uv, KEYPOINTS, cam, confidence=conf, min_confidence=0.5).ok
    # ... but not where six are asked for
    res = solve_pnp(uv, KEYPOINTS, cam, confidence=conf, min_confidence=0.5, min_inliers=6)
    assert not res.ok and "fewer than 6" in res.reason
    # with six or more inliers among eleven, a gross outlier still leaves a pose
    uv[0] += 80.0
    res = solve_pnp(uv, KEYPOINTS, cam, min_inliers=6)
    assert res.ok and res.inliers.sum() == 10 and not res.inliers[0]
