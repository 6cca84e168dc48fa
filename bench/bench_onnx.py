"""The whole inference pipeline (detector on the downscaled image, its refinement
pass, crop, pose network, decoding) on PyTorch eager and on ONNX Runtime, same
model, same images, same thread count: latency per image at batch 1, and how far
the two backends' boxes and poses lie apart end to end (``--agree``).

    python bench/bench_onnx.py                    # untrained quick-preset networks
    python bench/bench_onnx.py --run runs/quick   # a trained run (exported here)
    python bench/bench_onnx.py --preset paper --threads 2 --repeat 50
    python bench/bench_onnx.py --run runs/quick --images DIR --agree 100 --repeat 0

Latency does not depend on the weights, so without ``--run`` the networks of the
preset are built with random weights. Images are 1920x1200 8-bit gray (SPEED size)
with a bright spacecraft-sized patch, or ``--images DIR``. Prints median and 90th
percentile per image and the speed-up; targets: ONNX Runtime at most 50 ms per image
on 2 cores and at least 1.5x faster than eager.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def untrained_run(folder: Path, preset: str) -> Path:
    import torch

    from satpose.config import load_preset
    from satpose.geometry import Camera
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import save_weights

    cfg = load_preset(preset)
    torch.manual_seed(0)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yaml").write_text(cfg.to_yaml())
    det, pose = create_detector(cfg.model.detector), create_pose_net(cfg.model.pose)
    save_weights(folder / "detector.safetensors", det.state_dict(), kind="detector")
    save_weights(folder / "pose.safetensors", pose.state_dict(), kind="pose")
    (folder / "dataset.json").write_text(json.dumps({"camera": Camera.speed().to_dict()}))
    return folder


def make_images(n: int, seed: int = 0) -> list[np.ndarray]:
    import cv2

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = rng.integers(0, 20, (1200, 1920)).astype(np.uint8)
        w = int(rng.integers(80, 600))
        x, y = int(rng.integers(0, 1920 - w)), int(rng.integers(0, 1200 - w * 0.7))
        cv2.rectangle(img, (x, y), (x + w, y + int(w * 0.7)), int(rng.integers(120, 255)), -1)
        out.append(img)
    return out


def timed(fn, images, warmup: int, repeat: int) -> list[float]:
    for k in range(warmup):
        fn([images[k % len(images)]])
    times = []
    for k in range(repeat):
        t0 = time.perf_counter()
        fn([images[k % len(images)]])
        times.append(1e3 * (time.perf_counter() - t0))
    return times


def _infer_all(pred, images: list[np.ndarray], batch_size: int) -> dict[str, np.ndarray]:
    parts = [pred.infer(images[s : s + batch_size]) for s in range(0, len(images), batch_size)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _print_differences(title: str, ref: dict, got: dict) -> None:
    from satpose.metrics import rotation_error_deg

    sign = np.sign(np.sum(ref["q"] * got["q"], axis=1, keepdims=True))
    rows = {
        "coarse box (px)": np.abs(got["box_coarse"] - ref["box_coarse"]).max(1),
        "box (px)": np.abs(got["box"] - ref["box"]).max(1),
        "q component": np.abs(got["q"] * sign - ref["q"]).max(1),
        "r component (m)": np.abs(got["r"] - ref["r"]).max(1),
        "attitude (deg)": np.atleast_1d(rotation_error_deg(got["q"], ref["q"])),
    }
    print(title)
    for name, v in rows.items():
        print(f"  {name:<16} max {v.max():.2e}  median {np.median(v):.2e}")


def agreement(eager, ort, images: list[np.ndarray], batch_size: int = 16) -> None:
    """Print the largest and the median difference per image of the boxes (px), the
    quaternion and position components and the attitude (deg): ONNX Runtime against
    PyTorch, then PyTorch against itself with its detector's normalised boxes offset
    by 1e-6 (what the networks' own sensitivity makes of a float-level change)."""

    from satpose.inference.pipeline import Backend

    h, w = images[0].shape
    ref = _infer_all(eager, images, batch_size)
    got = _infer_all(ort, images, batch_size)
    _print_differences(
        f"end-to-end |ONNX Runtime - PyTorch|, {len(images)} images {w}x{h}:", ref, got
    )
    be = eager.pipeline.backend
    eager.pipeline.backend = Backend(lambda x: be.detect(x) + 1e-6, be.pose, be.name)
    try:
        nudged = _infer_all(eager, images, batch_size)
    finally:
        eager.pipeline.backend = be
    _print_differences("PyTorch, detector boxes + 1e-6 (normalised) vs as they are:", ref, nudged)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, help="trained run folder (default: untrained preset)")
    ap.add_argument("--preset", default="quick", help="preset for the untrained networks")
    ap.add_argument("--images", type=Path, help="folder of images (default: generated)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--exporter", default="dynamo", choices=["dynamo", "torchscript"])
    ap.add_argument("--keep", type=Path, help="write the export here (reused when present)")
    ap.add_argument("--agree", type=int, default=0, help="images for the agreement check")
    args = ap.parse_args()

    import torch

    from satpose.data.images import list_images, read_gray
    from satpose.inference.export import export_run
    from satpose.inference.predict import Predictor

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run = args.run or untrained_run(Path(tmp) / "run", args.preset)
        onnx_dir = args.keep or Path(tmp) / "onnx"
        if not (onnx_dir / "satpose_export.json").is_file():
            t0 = time.perf_counter()
            res = export_run(run, onnx_dir, exporter=args.exporter)
            print(f"export ({res.exporter}): {time.perf_counter() - t0:.1f} s, "
                  f"max |ORT - torch| on network outputs {res.max_abs_diff:.1e}")  # fmt: skip
        n = max(20, args.agree)
        images = (
            [read_gray(p) for p in list_images([args.images])[:n]]
            if args.images
            else make_images(max(10, args.agree))
        )
        eager = Predictor.from_run(run)
        ort = Predictor.from_export(onnx_dir, threads=args.threads)
        if args.agree:
            agreement(eager, ort, images[: args.agree])
        if not args.repeat:
            return
        h, w = images[0].shape
        print(f"images {w}x{h}, batch 1, {args.threads} threads, {args.repeat} timed runs "
              f"after {args.warmup} warm-up; torch {torch.__version__}")  # fmt: skip
        results = {}
        for name, fn in (("pytorch-eager", eager.predict), ("onnxruntime", ort.predict)):
            t = timed(fn, images, args.warmup, args.repeat)
            results[name] = statistics.median(t)
            p90 = float(np.percentile(t, 90))
            parts = fn([images[0]])[0].timings
            print(f"  {name:<14} median {results[name]:7.2f} ms/image  p90 {p90:7.2f} ms  "
                  f"(detector {parts['detector_ms']:.2f} ms, crop+pose+decode "
                  f"{parts['pose_ms']:.2f} ms)")  # fmt: skip
    speedup = results["pytorch-eager"] / results["onnxruntime"]
    ok_ms = results["onnxruntime"] <= 50.0
    print(f"speed-up ONNX Runtime vs eager: {speedup:.2f}x (target >= 1.5x: "
          f"{'met' if speedup >= 1.5 else 'NOT met'}); ONNX Runtime "
          f"{results['onnxruntime']:.1f} ms/image (target <= 50 ms: "
          f"{'met' if ok_ms else 'NOT met'})")  # fmt: skip


if __name__ == "__main__":
    main()
