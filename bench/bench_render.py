"""Rendering speed of `satpose render`: images per second at 1920x1200 and 480x300,
with one worker and with all cores.

Two numbers per setting:
  steady  one Renderer in this process, render + camera effects + JPEG/PNG encode,
          after a warm-up image (what a long run approaches per worker);
  dataset render_dataset end to end (worker start-up, files, labels, merge).

Usage: python bench/bench_render.py [--n 24] [--sizes 1920x1200,480x300] [--workers K]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def steady(size: tuple[int, int], n: int) -> float:
    import cv2

    from satpose.geometry import Camera
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.renderer import Renderer
    from satpose.render.scene import image_rng, sample_pose, sample_scene

    cam = Camera.speed().scaled(*size)
    renderer = Renderer(cam)

    def one(i: int) -> None:
        rng = image_rng(0, "bench", i)
        q, r = sample_pose(rng, cam)
        scene = sample_scene(rng, cam)
        lay = renderer.layers(q, r, scene)
        img = apply_camera_effects(lay, scene, cam)
        cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imencode(".png", lay.mask)

    one(10**6)  # warm-up: shader compilation, framebuffers
    t = time.perf_counter()
    for i in range(n):
        one(i)
    dt = time.perf_counter() - t
    renderer.release()
    return n / dt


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
    ap.add_argument("--n", type=int, default=24, help="images per measurement")
    ap.add_argument("--sizes", default="1920x1200,480x300")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="'all cores'")
    args = ap.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    print(f"cpu cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    print(
        f"{'size':>10} {'steady 1 worker':>16} {'dataset 1 worker':>17} "
        f"{f'dataset {args.workers} workers':>19}   (images/s)"
    )
    for w, h in sizes:
        s1 = steady((w, h), args.n)
        d1 = dataset((w, h), args.n, 1)
        dk = dataset((w, h), args.n, args.workers)
        print(f"{f'{w}x{h}':>10} {s1:16.2f} {d1:17.2f} {dk:19.2f}")


if __name__ == "__main__":
    main()
