"""Speed and accuracy of satpose.geometry and satpose.metrics.

    python bench/bench_geometry_metrics.py [--n 15000]

Prints: the time to score N poses (all metrics and the per-image table), to write
``per_image.csv`` and read it back as columns (what a report reads), and to
project Tango's 11 keypoints under N poses, against a loop of cv2.projectPoints;
the largest difference to OpenCV; the rotation-error accuracy of the atan2 form
against the plain 2 arccos |<q1, q2>| near 0 and 180 deg; the back-projection
round-trip error over the SPEED+ image.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from satpose.geometry import (
    Camera,
    backproject,
    multiply,
    project_camera_points,
    project_points,
    quat_from_axis_angle,
    random_quaternions,
    to_scipy,
)
from satpose.metrics import (
    PerImage,
    per_image_table,
    rotation_error_rad,
    speed_score,
    summarize,
    write_per_image_csv,
)
from satpose.tango import KEYPOINTS


def timed(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=15_000, help="number of poses (default 15000)")
    n = ap.parse_args().n
    rng = np.random.default_rng(0)
    q_gt = random_quaternions(n, rng)
    q_est = q_gt + 0.01 * rng.normal(size=q_gt.shape)
    r_gt = np.column_stack(
        [rng.uniform(-1, 1, n), rng.uniform(-0.6, 0.6, n), rng.uniform(3, 40, n)]
    )
    r_est = r_gt + 0.02 * rng.normal(size=r_gt.shape)
    names = [f"img{i:06d}.jpg" for i in range(n)]

    t, _ = timed(lambda: rotation_error_rad(q_est, q_gt))
    print(f"rotation_error_rad, {n} poses: {t * 1e3:.2f} ms")
    t, _ = timed(lambda: speed_score(q_est, r_est, q_gt, r_gt, apply_thresholds=True))
    print(f"speed_score (SPEED+), {n} poses: {t * 1e3:.2f} ms")
    t, _ = timed(lambda: summarize(per_image_table(names, q_est, r_est, q_gt, r_gt)))
    print(f"per_image_table + summarize, {n} poses: {t * 1e3:.1f} ms")
    rows = per_image_table(names, q_est, r_est, q_gt, r_gt)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "per_image.csv"
        t_w, _ = timed(lambda: write_per_image_csv(path, rows))
        t_r, _ = timed(lambda: PerImage.read(path))
    print(f"per_image.csv, {n} rows: write {t_w * 1e3:.0f} ms, read as columns {t_r * 1e3:.0f} ms")

    cam = Camera.speedplus()
    t_ours, uv = timed(lambda: project_points(KEYPOINTS, q_gt, r_gt, cam))
    m = min(n, 2000)

    def opencv_loop():
        out = np.empty((m, len(KEYPOINTS), 2))
        for i in range(m):
            rvec = to_scipy(q_gt[i]).as_rotvec()
            p, _ = cv2.projectPoints(KEYPOINTS, rvec, r_gt[i], cam.K, cam.dist_coeffs)
            out[i] = p.reshape(-1, 2)
        return out

    t_cv, uv_cv = timed(opencv_loop, repeat=1)
    diff = np.nanmax(np.abs(uv[:m] - uv_cv))
    print(
        f"project_points, {n} poses x 11 keypoints, SPEED+ distortion: {t_ours * 1e3:.1f} ms "
        f"({t_ours / n * 1e6:.2f} us/pose); cv2.projectPoints loop: "
        f"{t_cv / m * 1e6:.1f} us/pose; max |difference| {diff:.2e} px"
    )

    print("rotation error of a known small angle (rad): atan2 form vs 2 arccos |<q1, q2>|")
    base = random_quaternions(1000, rng)
    axis = rng.normal(size=(1000, 3))
    for angle in (1e-8, 1e-6, 1e-4, 1e-2, math.pi - 1e-6):
        q2 = multiply(base, quat_from_axis_angle(axis, np.full(1000, angle)))
        ours = np.abs(rotation_error_rad(base, q2) - angle).max()
        dot = np.clip(np.abs(np.sum(base * q2, axis=1)), 0, 1)
        naive = np.abs(2 * np.arccos(dot) - angle).max()
        print(f"  angle {angle:.3g}: max error atan2 {ours:.1e}, arccos {naive:.1e}")

    u, v = np.meshgrid(np.linspace(0, 1919, 97), np.linspace(0, 1199, 61))
    uv_grid = np.stack([u, v], -1).reshape(-1, 2)
    depth = np.full(len(uv_grid), 10.0)
    p = backproject(uv_grid, depth, cam)
    uv_back, _ = project_camera_points(p, cam)
    print(
        "backproject -> project over the SPEED+ image: max error "
        f"{np.abs(uv_back - uv_grid).max():.1e} px"
    )


if __name__ == "__main__":
    main()
