"""The whole inference pipeline (detector on the downscaled image, its refinement
pass, crop, pose network, decoding) on PyTorch eager and on ONNX Runtime, same
model, same images, same thread count: latency per image at batch 1, and how far
the two backends' boxes and poses lie apart end to end (``--agree``).

    python bench/bench_onnx.py                    # untrained quick-preset networks
    python bench/bench_onnx.py --run runs/quick   # a trained run (exported here)
    python bench/bench_onnx.py --preset paper --threads 2 --repeat 50
    python bench/bench_onnx.py --run tango-quick --render 100 --agree 100 --repeat 0

Latency does not depend on the weights, so without ``--run`` the networks of the
preset are built with random weights. Images are 1920x1200 8-bit gray (SPEED size)
with a bright spacecraft-sized patch, ``--images DIR``, or ``--render N`` test images
rendered here (``--size``, ``--seed``). Prints median and 90th percentile per image
and the speed-up; targets: ONNX Runtime at most 50 ms per image on 2 cores and at
least 1.5x faster than eager.

``--agree N`` compares the poses of the two backends on N images (a trained run and
rendered images make sense of it): how many agree within 1e-4 in every component of
q and r, the largest attitude (deg) and position (cm) difference, and whether the
same method (fused, the transformer where it falls back, keypoints) was chosen on
every image; targets: at least 99 of 100 within 1e-4, none over 0.5 deg or 1 cm,
the same method on every image. The same is printed with one network swapped at a
time (which network's rounding the rest of the pipeline carries furthest) and for
PyTorch against itself with its pose network's outputs moved by 1e-6 (what the
decoding alone, keypoints and PnP, makes of float rounding) and with its detector's
boxes moved by 1e-6.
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


def render_images(folder: Path, n: int, size: tuple[int, int], seed: int) -> list[np.ndarray]:
    """``n`` SPEED-layout test images rendered into ``folder`` (satpose's renderer)."""
    # torch (through triton) imported after an OpenGL context in one process crashes
    # Mesa's llvmpipe; imported first it does not
    import torch._dynamo  # noqa: F401

    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.render import render_dataset

    render_dataset(folder, n_train=0, n_test=n, size=size, seed=seed, progress=False)
    split = Dataset.open(folder).split("test")
    return [read_gray(split.image_path(label)) for label in split.labels]


def _infer_all(pred, images: list[np.ndarray], batch_size: int) -> dict[str, np.ndarray]:
    parts = [pred.infer(images[s : s + batch_size]) for s in range(0, len(images), batch_size)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "poses"}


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
        print(f"  {name:<16} max {np.nanmax(v):.2e}  median {np.nanmedian(v):.2e}")


#: Agreement targets: share of images within TOL in every pose component, and the
#: largest attitude (deg) and position (cm) difference on any image.
TOL, SHARE, MAX_DEG, MAX_CM = 1e-4, 0.99, 0.5, 1.0


def pose_agreement(ref: dict, got: dict) -> dict:
    """Per image: the largest component difference of q (sign aligned) and r (m), the
    attitude (deg) and position (cm) differences, and whether the method is the same.
    Poses NaN in both (no pose) agree; NaN in one only differ by inf."""
    from satpose.metrics import rotation_error_deg

    sign = np.where(np.sum(ref["q"] * got["q"], axis=1, keepdims=True) < 0, -1.0, 1.0)
    d = np.concatenate([np.abs(got["q"] * sign - ref["q"]), np.abs(got["r"] - ref["r"])], 1)
    both = np.isnan(np.concatenate([ref["q"], ref["r"]], 1)) & np.isnan(
        np.concatenate([got["q"], got["r"]], 1)
    )
    d = np.where(both, 0.0, np.where(np.isnan(d), np.inf, d))
    none = both.all(1)
    deg = np.where(none, 0.0, np.nan_to_num(rotation_error_deg(got["q"], ref["q"]), nan=180.0))
    cm = np.where(none, 0.0, np.nan_to_num(100 * np.linalg.norm(got["r"] - ref["r"], axis=1),
                                           nan=np.inf))  # fmt: skip
    same = np.asarray(ref["method"]).astype(str) == np.asarray(got["method"]).astype(str)
    return {"component": d.max(1), "deg": deg, "cm": cm, "same_method": same}


def print_agreement(title: str, ref: dict, got: dict) -> dict:
    """Print :func:`pose_agreement`'s summary against the targets, and the images that
    miss them; returns the summary."""
    a = pose_agreement(ref, got)
    n = len(a["deg"])
    within = int((a["component"] <= TOL).sum())
    same = int(a["same_method"].sum())
    ok = within >= np.ceil(SHARE * n) and a["deg"].max() <= MAX_DEG and a["cm"].max() <= MAX_CM
    ok = ok and same == n
    print(f"{title}\n  {within} of {n} images within {TOL:g} in every component of q and r; "
          f"max {a['deg'].max():.3g} deg, {a['cm'].max():.3g} cm; the same method on {same} "
          f"of {n} (targets: >= {SHARE:.0%} within {TOL:g}, none > {MAX_DEG} deg or "
          f"{MAX_CM} cm, the same method everywhere: {'met' if ok else 'NOT met'})")  # fmt: skip
    methods = np.asarray(ref["method"]).astype(str)
    for i in np.flatnonzero((a["component"] > TOL) | ~a["same_method"])[:10]:
        other = str(np.asarray(got["method"])[i])
        print(f"    image {i}: {methods[i]}{'' if other == methods[i] else ' / ' + other}, "
              f"{a['component'][i]:.1e} in a component, {a['deg'][i]:.3g} deg, "
              f"{a['cm'][i]:.3g} cm")  # fmt: skip
    return {"n": n, "within": within, "same_method": same, "max_deg": float(a["deg"].max()),
            "max_cm": float(a["cm"].max()), "met": bool(ok)}  # fmt: skip


def _moved(be, *, boxes: bool = False, outputs: bool = False, seed: int = 0):
    """``be`` with its detector's boxes moved by 1e-6 (normalised) or its pose network's
    outputs moved by a random +-1e-6 each (seeded: the same for every run)."""
    from satpose.inference.pipeline import Backend

    rng = np.random.default_rng(seed)

    def pose(x):
        out = be.pose(x)
        if not outputs:
            return out
        return {
            k: v + rng.choice([-1e-6, 1e-6], np.shape(v)).astype(v.dtype) for k, v in out.items()
        }

    detect = (lambda x: be.detect(x) + 1e-6) if boxes else be.detect
    return Backend(detect, pose, be.name)


def agreement(eager, ort, images: list[np.ndarray], batch_size: int = 16) -> dict:
    """Print the differences per image of the boxes (px), the quaternion and position
    components and the attitude (deg), and the agreement against the targets
    (:func:`print_agreement`): ONNX Runtime against PyTorch end to end; with only
    the pose network, then only the detector on ONNX Runtime; PyTorch with its pose
    network's outputs moved by 1e-6 (the decoding's own sensitivity) and with its
    detector's boxes moved by 1e-6 (the networks')."""
    from satpose.inference.pipeline import Backend

    h, w = images[0].shape
    ref = _infer_all(eager, images, batch_size)
    got = _infer_all(ort, images, batch_size)
    _print_differences(
        f"end-to-end |ONNX Runtime - PyTorch|, {len(images)} images {w}x{h}:", ref, got
    )
    summary = print_agreement("ONNX Runtime against PyTorch, end to end:", ref, got)
    be, bo = eager.pipeline.backend, ort.pipeline.backend
    runs = {
        "ONNX Runtime pose network, PyTorch detector": Backend(be.detect, bo.pose, "mixed"),
        "ONNX Runtime detector, PyTorch pose network": Backend(bo.detect, be.pose, "mixed"),
        "PyTorch, pose network outputs moved by 1e-6 (decoding alone)": _moved(be, outputs=True),
        "PyTorch, detector boxes moved by 1e-6 (normalised)": _moved(be, boxes=True),
    }
    for title, backend in runs.items():
        eager.pipeline.backend = backend
        try:
            other = _infer_all(eager, images, batch_size)
        finally:
            eager.pipeline.backend = be
        print_agreement(f"{title}, against PyTorch:", ref, other)
    return summary


def _images(args, folder: Path) -> list[np.ndarray]:
    from satpose.data.images import list_images, read_gray

    n = max(20, args.agree)
    if args.render:
        return render_images(folder, max(args.render, args.agree), args.size, args.seed)
    if args.images:
        return [read_gray(p) for p in list_images([args.images])[:n]]
    return make_images(max(10, args.agree))


def _latency(args, eager, ort, images: list[np.ndarray]) -> None:
    import torch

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, help="trained run folder (default: untrained preset)")
    ap.add_argument("--preset", default="quick", help="preset for the untrained networks")
    ap.add_argument("--images", type=Path, help="folder of images (default: generated)")
    ap.add_argument("--render", type=int, default=0, help="render this many test images")
    ap.add_argument("--size", type=lambda v: tuple(map(int, v.split("x"))), default=(960, 600),
                    help="WIDTHxHEIGHT of the rendered images")  # fmt: skip
    ap.add_argument("--seed", type=int, default=9001, help="seed of the rendered images")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=40)
    ap.add_argument("--exporter", default="dynamo", choices=["dynamo", "torchscript"])
    ap.add_argument("--keep", type=Path, help="write the export here (reused when present)")
    ap.add_argument("--agree", type=int, default=0, help="images for the agreement check")
    args = ap.parse_args()

    import torch

    from satpose.inference.export import export_run
    from satpose.inference.predict import Predictor

    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        images = _images(args, Path(tmp) / "images")
        run = args.run or untrained_run(Path(tmp) / "run", args.preset)
        onnx_dir = args.keep or Path(tmp) / "onnx"
        if not (onnx_dir / "satpose_export.json").is_file():
            t0 = time.perf_counter()
            res = export_run(run, onnx_dir, exporter=args.exporter)
            print(f"export ({res.exporter}): {time.perf_counter() - t0:.1f} s, "
                  f"max |ORT - torch| on network outputs {res.max_abs_diff:.1e}")  # fmt: skip
        eager = Predictor.from_run(run)
        ort = Predictor.from_export(onnx_dir, threads=args.threads)
        if args.agree:
            agreement(eager, ort, images[: args.agree])
        if args.repeat:
            _latency(args, eager, ort, images)


if __name__ == "__main__":
    main()
