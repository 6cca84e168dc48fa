"""Time `validate_dataset` on a SPEED-layout dataset of 15,000 labels.

The images are tiny (32x20 PNG, with a camera.json scaled to match) so that the
numbers measure validate itself, not disk throughput on big files:

    .venv/bin/python bench/bench_validate.py [--n 15000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from satpose.data import Label, write_camera, write_split
from satpose.data.label_checks import pose_findings
from satpose.data.validate import _load_rows, check_images, validate_dataset
from satpose.geometry import Camera, backproject, random_quaternions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=15000, help="number of labels")
    args = ap.parse_args()
    camera = Camera.speed().scaled(32, 20)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        # SPEED-like poses, vectorised: uniform attitude, distance 3-40 m, centre in frame
        q = random_quaternions(args.n, rng)
        uv = rng.uniform([8, 5], [24, 15], (args.n, 2))
        ray = backproject(uv, np.ones(args.n), camera)
        r = ray / np.linalg.norm(ray, axis=1, keepdims=True) * rng.uniform(3, 40, (args.n, 1))
        labels = [Label(f"img{i:06d}.png", q[i], r[i]) for i in range(args.n)]
        write_camera(root, camera)
        paths = write_split(root, "speed", "train", labels)
        png = cv2.imencode(".png", np.full((20, 32), 40, np.uint8))[1].tobytes()
        for lb in labels:
            (paths.image_dir / lb.filename).write_bytes(png)
        print(f"wrote {args.n} labels and images in {time.perf_counter() - t0:.1f} s")
        # label checks alone (parse, pose checks incl. projection), best of 3
        best = min(
            _time(lambda: pose_findings(_load_rows(paths.label_file, "speed")[0], camera))
            for _ in range(3)
        )
        print(f"label checks only       : {best:6.2f} s  ({args.n} labels)")
        # the check before training / evaluation: every image's header and end marker
        files = [paths.image_dir / lb.filename for lb in labels]
        best = min(_time(lambda: check_images(files, camera)) for _ in range(3))
        print(f"check_images (train)    : {best:6.2f} s  ({args.n} images; best of 3)")
        for decode in ("none", "sample", "all"):
            times, report = [], None
            for _ in range(3):
                t = time.perf_counter()
                report = validate_dataset(root, decode=decode, sample=200)
                times.append(time.perf_counter() - t)
            assert report.ok, report.problems[:3]
            print(
                f"validate --decode {decode:<6}: {min(times):6.2f} s  "
                f"({report.n_labels} labels, {report.n_header_checked} headers read, "
                f"{report.n_decoded} decoded; best of 3)"
            )


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
