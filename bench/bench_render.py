"""Rendering speed of `satpose render` (SPEED layout; JPEG, 1-bit mask PNG and label
written): images per second with one worker and with all cores, the time of each
stage per image, and the speed targets.

  steady   one Renderer in this process after a warm-up image: render, camera
           effects, JPEG and mask encoding (what a long run approaches per worker);
  dataset  render_dataset end to end: worker start-up, files, labels, merge;
  stages   median CPU milliseconds per image of each stage (every thread's), black
           sky and Earth apart.

The targets compare the all-cores dataset rate with the format-1 renderer's: the rates
its speed issue measured on the idle 2-core development machine, or with --format1 a
format-1 source tree measured in the same run (see docs/rendering.md).

  appearances  --appearances speed,random: CPU and wall milliseconds per image of the
           whole per-image pipeline (scene, render, effects, JPEG, mask, box and
           visibility) for each appearance at 960x600 (--sizes), their images
           interleaved in one renderer so that both see the same load, and the ratio
           against the randomised look's budget (1.5x the speed look).

Usage: python bench/bench_render.py [--sizes 1920x1200,960x600,480x300] [--workers K]
       [--scale 1.0] [--no-stages] [--format1 TREE]
       python bench/bench_render.py --appearances speed,random [--n 300] [--sizes 960x600]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

#: Images per dataset measurement at each size (about 10 s at the target rate, so that
#: the workers' start-up, about 2 s, is a small share).
N_IMAGES = {(1920, 1200): 240, (960, 600): 600, (480, 300): 1200}
#: The format-1 renderer with all (2) cores of the idle development machine, as its
#: speed issue measured it (images per second); --format1 measures it in this run.
FORMAT1_RATE = {(1920, 1200): 5.3, (960, 600): 11.7}
TARGET_1920, GOAL_1920, TARGET_RATIO = 20.0, 40.0, 10.0
#: The randomised appearance may cost at most this many times the speed one per image.
APPEARANCE_BUDGET = 1.5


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
    """CPU seconds of each stage of one image, the rasteriser's threads included (each
    stage waits for its OpenGL work)."""
    import cv2
    import numpy as np

    from satpose.geometry import matrix_from_quat
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.layers import mask_png

    cam, times = renderer.camera, {}

    def clock(name, f, *a):
        t0 = time.process_time()  # CPU time of every thread: what a shared core pays
        out = f(*a)
        times[name] = time.process_time() - t0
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
    """Median CPU ms per image of each stage, for black-sky and Earth images."""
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


def dataset_format1(tree: str, size: tuple[int, int], n: int, workers: int) -> float:
    """:func:`dataset` of the package in the source tree ``tree`` (an earlier renderer)."""
    import subprocess
    import sys

    code = (
        "import tempfile, time; from pathlib import Path; import satpose\n"
        f"assert Path(satpose.__file__).is_relative_to({str(Path(tree).resolve())!r})\n"
        "from satpose.render import render_dataset\n"
        "with tempfile.TemporaryDirectory() as tmp:\n"
        "    t = time.perf_counter()\n"
        f"    render_dataset(Path(tmp) / 'ds', n_train={n}, n_test=0, size={tuple(size)}, "
        f"workers={workers}, progress=False)\n"
        f"    print({n} / (time.perf_counter() - t))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
    # run outside this checkout: `python -c` puts the working folder first on the path
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tree
    )
    if out.returncode:
        raise SystemExit(f"--format1 {tree}: {out.stderr.strip().splitlines()[-1]}")
    return float(out.stdout.split()[-1])


def startup(size: tuple[int, int], workers: int) -> float:
    """Seconds to a finished dataset of one image per worker: mostly start-up."""
    t = time.perf_counter()
    dataset(size, workers, workers)
    return time.perf_counter() - t


def _one_image(renderer, cam, appearance, i: int) -> None:
    """Everything a worker does for one image but the file writes."""
    import cv2

    from satpose.render.appearance import draw_scene
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.layers import mask_png
    from satpose.render.scene import image_rng, sample_pose

    rng = image_rng(0, "bench", i)
    q, r = sample_pose(rng, cam)
    scene = draw_scene(rng, cam, appearance)
    lay = renderer.layers(q, r, scene)
    img = apply_camera_effects(lay, scene, cam, renderer.work)
    cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    mask_png(lay)
    _box_and_visibility(lay, q, r, cam)


def appearances(size: tuple[int, int], n: int, names: list[str]) -> dict[str, tuple[float, float]]:
    """(CPU ms, wall ms) per image of each appearance, the images of all interleaved in
    one renderer (one rasteriser and OpenCV thread, as a worker), after a warm-up of
    each (which also builds the randomised Earth's bank and programs)."""
    import cv2

    from satpose.geometry import Camera
    from satpose.render.appearance import load_appearance
    from satpose.render.renderer import Renderer

    os.environ.setdefault("LP_NUM_THREADS", "0")
    cv2.setNumThreads(0)
    cam = Camera.speed().scaled(*size)
    renderer = Renderer(cam)
    looks = [load_appearance(a) for a in names]
    cpu = dict.fromkeys(names, 0.0)
    wall = dict.fromkeys(names, 0.0)
    for look in looks:
        for i in range(8):  # warm-up: every Earth family's program
            _one_image(renderer, cam, look, n + i)
    for i in range(n):
        for name, look in zip(names, looks, strict=True):
            c0, t0 = time.process_time(), time.perf_counter()
            _one_image(renderer, cam, look, i)
            cpu[name] += time.process_time() - c0
            wall[name] += time.perf_counter() - t0
    renderer.release()
    return {k: (1000 * cpu[k] / n, 1000 * wall[k] / n) for k in names}


def main_appearances(names: list[str], sizes, n: int) -> None:
    print(f"cpu cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    for w, h in sizes:
        res = appearances((w, h), n, names)
        base = res[names[0]][0]
        print(f"{w}x{h}, {n} images each, ms per image (CPU / wall), ratio in CPU time:")
        for name, (c, t) in res.items():
            print(f"  {name:10s} {c:7.1f} {t:7.1f}  {c / base:5.2f}x")
        for name, (c, _) in list(res.items())[1:]:
            ok = c <= APPEARANCE_BUDGET * base
            print(
                f"  {'met    ' if ok else 'NOT met'}  {name}: {c / base:.2f}x {names[0]} "
                f"(budget {APPEARANCE_BUDGET}x)"
            )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1920x1200,960x600,480x300")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="'all cores'")
    ap.add_argument("--scale", type=float, default=1.0, help="times the image counts")
    ap.add_argument("--no-stages", action="store_true")
    ap.add_argument(
        "--format1",
        metavar="TREE",
        help="a source tree of the format-1 renderer (git archive 67ffb25 satpose | "
        "tar -x -C TREE): its all-cores rate, measured after this one's",
    )
    ap.add_argument(
        "--appearances",
        metavar="A,B",
        help="compare the per-image time of these appearances (the first is the "
        "baseline), e.g. speed,random; --sizes defaults to 960x600 then",
    )
    ap.add_argument("--n", type=int, default=300, help="images per appearance")
    args = ap.parse_args()
    if args.appearances:
        sizes_text = args.sizes if args.sizes != ap.get_default("sizes") else "960x600"
        sizes = [tuple(int(v) for v in s.split("x")) for s in sizes_text.split(",")]
        main_appearances(args.appearances.split(","), sizes, args.n)
        return
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    k = args.workers
    print(f"cpu cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f}")
    print(
        f"{'size':>10} {'images':>6} {'steady 1':>9} {'dataset 1':>10} {f'dataset {k}':>10}"
        f" {'format 1':>9} {'ratio':>6} {'start-up':>9}   (images/s; start-up: s)"
    )
    met = []
    for w, h in sizes:
        n = max(8, round(N_IMAGES.get((w, h), 200) * args.scale))
        s1 = steady((w, h), min(n, 200))
        d1 = dataset((w, h), n, 1)
        dk = dataset((w, h), n, k)
        up = startup((w, h), k)
        base = FORMAT1_RATE.get((w, h))
        if args.format1:
            base = round(dataset_format1(args.format1, (w, h), n, k), 2)
        ratio = f"{dk / base:6.1f}" if base else f"{'-':>6}"
        print(
            f"{f'{w}x{h}':>10} {n:6d} {s1:9.1f} {d1:10.1f} {dk:10.1f} "
            f"{base if base else '-':>9} {ratio} {up:9.1f}"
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
            print(f"stages at {w}x{h}, median CPU ms per image (black sky / Earth):")
            for name in res["earth"]:
                b, e = res["black"].get(name), res["earth"][name]
                print(f"  {name:32s} {f'{b:.1f}' if b is not None else '-':>7} {e:7.1f}")


if __name__ == "__main__":
    main()
