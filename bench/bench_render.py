"""Rendering speed of `satpose render` (SPEED layout; JPEG, 1-bit mask PNG and label
written): images per second with one worker and with all cores, the time of each
stage per image, and the speed targets.

  steady   one Renderer in this process after a warm-up image: render, camera
           effects, JPEG and mask encoding (what a long run approaches per worker);
  dataset  render_dataset end to end: worker start-up, files, labels, merge;
  stages   median milliseconds per image of each stage, black sky and Earth apart.

The targets compare the all-cores dataset rate with the format-1 renderer's, measured
on a 2-core machine with this script's options (see docs/rendering.md).

Usage: python bench/bench_render.py [--sizes 1920x1200,960x600,480x300] [--workers K]
       [--scale 1.0] [--no-stages]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

#: Images per measurement at each size (about 10 s of rendering at the target rate).
N_IMAGES = {(1920, 1200): 120, (960, 600): 300, (480, 300): 600}
#: The format-1 renderer on the 2-core development machine (dataset, 2 workers,
#: the counts above; load average below 0.5 before the run): images per second.
FORMAT1_RATE = {(1920, 1200): 5.1, (960, 600): 17.0, (480, 300): 29.0}
TARGET_1920, GOAL_1920, TARGET_RATIO = 20.0, 40.0, 10.0


def _scenes(cam, n: int, seed: int = 0):
    from satpose.render.scene import image_rng, sample_pose, sample_scene

    for i in range(n):
        rng = image_rng(seed, "bench", i)
        q, r = sample_pose(rng, cam)
        yield q, r, sample_scene(rng, cam)


def steady(size: tuple[int, int], n: int) -> float:
    """Images per second of render + effects + encoding in this process."""
    import cv2

    from satpose.geometry import Camera
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.layers import mask_png
    from satpose.render.renderer import Renderer

    cam = Camera.speed().scaled(*size)
    renderer = Renderer(cam)
    scenes = list(_scenes(cam, n + 1))
    t = 0.0
    for i, (q, r, scene) in enumerate(scenes):
        t0 = time.perf_counter()
        lay = renderer.layers(q, r, scene)
        img = apply_camera_effects(lay, scene, cam, renderer.work)
        cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        mask_png(lay)
        if i:  # the first is the warm-up
            t += time.perf_counter() - t0
    renderer.release()
    return n / t


def _box_and_visibility(lay, q, r, cam) -> None:
    from satpose.render.generate import _mask_box
    from satpose.render.renderer import keypoint_visibility

    _mask_box(lay)
    keypoint_visibility(lay, q, r, cam)


def _stage_times(renderer, q, r, scene) -> dict[str, float]:
    """Seconds of each stage of one image (each stage waits for its OpenGL work)."""
    import cv2
    import numpy as np

    from satpose.geometry import matrix_from_quat
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.layers import mask_png

    cam, times = renderer.camera, {}

    def clock(name, f, *a):
        t0 = time.perf_counter()
        out = f(*a)
        times[name] = time.perf_counter() - t0
        return out

    R, t = matrix_from_quat(np.asarray(q)), np.asarray(r)
    sun = np.asarray(scene.sun) / np.linalg.norm(scene.sun)
    clock("sky (Earth)", renderer._sky, scene, sun)
    clock("spacecraft (shadow, pass, read)", renderer._spacecraft, R, t, sun, scene)
    lay = clock("layers (sky + spacecraft)", renderer.layers, q, r, scene)
    img = clock("camera effects", apply_camera_effects, lay, scene, cam, renderer.work)
    clock("JPEG", cv2.imencode, ".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    clock("mask PNG", mask_png, lay)
    clock("box, visibility", _box_and_visibility, lay, q, r, cam)
    return times


def stages(size: tuple[int, int], n: int) -> dict[str, dict[str, float]]:
    """Median ms per image of each stage, for black-sky and Earth images."""
    import numpy as np

    from satpose.geometry import Camera
    from satpose.render.renderer import Renderer

    cam = Camera.speed().scaled(*size)
    renderer = Renderer(cam)
    times: dict[str, dict[str, list[float]]] = {"black": {}, "earth": {}}
    for i, (q, r, scene) in enumerate(_scenes(cam, n + 1, seed=1)):
        for name, t in _stage_times(renderer, q, r, scene).items():
            if i:  # the first is the warm-up
                times[scene.background].setdefault(name, []).append(t)
    renderer.release()
    return {k: {s: 1000 * float(np.median(v)) for s, v in d.items()} for k, d in times.items()}


def dataset(size: tuple[int, int], n: int, workers: int) -> float:
    from satpose.render import render_dataset

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        render_dataset(
            Path(tmp) / "ds", n_train=n, n_test=0, size=size, workers=workers, progress=False
        )
        return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1920x1200,960x600,480x300")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="'all cores'")
    ap.add_argument("--scale", type=float, default=1.0, help="times the image counts")
    ap.add_argument("--no-stages", action="store_true")
    args = ap.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    k = args.workers
    print(f"cpu cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    print(
        f"{'size':>10} {'images':>6} {'steady 1':>9} {'dataset 1':>10} {f'dataset {k}':>10}"
        f" {'format 1':>9} {'ratio':>6}   (images/s)"
    )
    met = []
    for w, h in sizes:
        n = max(8, round(N_IMAGES.get((w, h), 200) * args.scale))
        s1 = steady((w, h), min(n, 200))
        d1 = dataset((w, h), n, 1)
        dk = dataset((w, h), n, k)
        base = FORMAT1_RATE.get((w, h))
        ratio = f"{dk / base:6.1f}" if base else f"{'-':>6}"
        print(
            f"{f'{w}x{h}':>10} {n:6d} {s1:9.1f} {d1:10.1f} {dk:10.1f} "
            f"{base if base else '-':>9} {ratio}"
        )
        if base:
            met.append((f"{w}x{h}: {TARGET_RATIO:.0f}x format 1", dk >= TARGET_RATIO * base))
        if (w, h) == (1920, 1200):
            met.append(
                (f"1920x1200: >= {TARGET_1920:.0f} images/s ({k} workers)", dk >= TARGET_1920)
            )
            met.append((f"1920x1200: goal {GOAL_1920:.0f} images/s", dk >= GOAL_1920))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    for name, ok in met:
        print(f"  {'met    ' if ok else 'NOT met'}  {name}")
    if not args.no_stages:
        for w, h in sizes:
            res = stages((w, h), 40)
            print(f"stages at {w}x{h}, median ms per image (black sky / Earth):")
            for name in res["earth"]:
                b, e = res["black"].get(name), res["earth"][name]
                print(f"  {name:32s} {f'{b:.1f}' if b is not None else '-':>7} {e:7.1f}")


if __name__ == "__main__":
    main()
