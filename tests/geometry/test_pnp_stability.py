"""PnP is deterministic and stable: the same keypoints give the same pose, whatever
OpenCV's global generator holds, and keypoints moved by float rounding (1e-6 px) give
the same pose to 1e-4 even with noisy keypoints and outliers near the thresholds,
where RANSAC's best sample changes."""

from __future__ import annotations

import cv2
import numpy as np

from satpose.geometry import Camera, project_points, random_quaternions
from satpose.geometry.pnp import PnPResult, solve_pnp
from satpose.tango import KEYPOINTS

CAM = Camera.speed().scaled(960, 600)


def _hard_cases(n: int, seed: int):
    """Keypoints with noise of 0.3-0.6 times the inlier threshold and one to three
    outliers at 1-4 times it (many keypoints near a threshold), half of them with a
    prior: ``(uv, ransac_px, prior)``."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        q = random_quaternions(1, rng)[0]
        z = rng.uniform(4.0, 25.0)
        r = np.array([rng.uniform(-0.1, 0.1) * z, rng.uniform(-0.1, 0.1) * z, z])
        t = rng.uniform(1.0, 6.0)
        uv = project_points(KEYPOINTS, q, r, CAM)
        uv = uv + rng.normal(0.0, rng.uniform(0.3, 0.6) * t, uv.shape)
        m = int(rng.integers(1, 4))
        idx = rng.choice(11, m, replace=False)
        ang = rng.uniform(0.0, 2 * np.pi, m)
        uv[idx] += rng.uniform(1.0, 4.0, (m, 1)) * t * np.stack([np.cos(ang), np.sin(ang)], 1)
        prior = (q, r * rng.uniform(0.9, 1.1)) if k % 2 else None
        yield uv, t, prior


def _same(a: PnPResult, b: PnPResult) -> float:
    """Largest component difference of two poses (q up to sign: the same attitude)."""
    s = 1.0 if a.q @ b.q >= 0 else -1.0
    return float(max(np.abs(a.q - s * b.q).max(), np.abs(a.r - b.r).max()))


def test_identical_calls_give_identical_poses() -> None:
    for uv, t, prior in _hard_cases(60, seed=1):
        kw = dict(ransac_px=t, min_inliers=6, prior=prior)
        a, b = solve_pnp(uv, KEYPOINTS, CAM, **kw), solve_pnp(uv.copy(), KEYPOINTS, CAM, **kw)
        assert a.ok == b.ok and a.reason == b.reason
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.r, b.r)
        np.testing.assert_array_equal(a.inliers, b.inliers)


def test_opencvs_global_generator_neither_matters_nor_changes() -> None:
    """OpenCV's RANSAC seeds a generator of its own on every call: ``cv2.setRNGSeed``
    does not change the pose, and solving leaves the global generator where it was."""
    cases = list(_hard_cases(20, seed=2))
    ref = [solve_pnp(uv, KEYPOINTS, CAM, ransac_px=t, min_inliers=6) for uv, t, _ in cases]
    for seed in (0, 7, 12345):
        cv2.setRNGSeed(seed)
        cv2.randu(np.zeros(5), 0.0, 1.0)  # the global generator moved on
        for (uv, t, _), r0 in zip(cases, ref, strict=True):
            res = solve_pnp(uv, KEYPOINTS, CAM, ransac_px=t, min_inliers=6)
            assert res.ok == r0.ok and (not r0.ok or _same(res, r0) == 0.0)
    draws = []
    for solve in (False, True):
        cv2.setRNGSeed(99)
        if solve:
            solve_pnp(cases[0][0], KEYPOINTS, CAM, ransac_px=cases[0][1])
        draws.append(cv2.randu(np.zeros(4), 0.0, 1.0).copy())
    np.testing.assert_array_equal(draws[0], draws[1])


def test_keypoints_moved_by_float_rounding_give_the_same_pose() -> None:
    """400 hard cases (noisy keypoints, outliers near the thresholds, with and
    without a prior), each solved again with every keypoint moved by up to 1e-6 px:
    the same success, the same inliers and poses within 1e-4 in every component.
    Refitting once on RANSAC's inliers (the former solver) fails 3 of these 400:
    RANSAC's best sample changes, and with it the inliers and the pose (by up to 0.78
    in a component)."""
    rng = np.random.default_rng(3)
    worst, n_ok = 0.0, 0
    for uv, t, prior in _hard_cases(400, seed=4):
        kw = dict(ransac_px=t, min_inliers=6, prior=prior)
        a = solve_pnp(uv, KEYPOINTS, CAM, **kw)
        b = solve_pnp(uv + rng.uniform(-1e-6, 1e-6, uv.shape), KEYPOINTS, CAM, **kw)
        assert a.ok == b.ok, (a.reason, b.reason)
        if a.ok:
            n_ok += 1
            worst = max(worst, _same(a, b))
            np.testing.assert_array_equal(a.inliers, b.inliers)
    assert n_ok > 350 and worst < 1e-4, (n_ok, worst)
