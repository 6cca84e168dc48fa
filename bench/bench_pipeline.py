"""Pipeline benchmark: the ``quick`` preset trained from nothing, then scored.

1. renders a fresh training set (SPEED+ layout: synthetic/train + synthetic/validation),
   a separate synthetic test set (another seed) and a lightbox-domain test set
   (a third seed), all at ``--size``;
2. trains the quick preset on the training set for at most ``--minutes`` (model
   selection on synthetic/validation only; the test sets are never seen);
3. scores the best model on the synthetic test set and on the lightbox test set
   with and without histogram matching (Table II, SPEED / SPEED+ scores);
4. measures training images per second and detector + pose latency per image at
   batch 1.

Prints numbers (and writes them to OUT/bench.json); nothing is asserted.

    python bench/bench_pipeline.py --out /tmp/satpose-bench
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ")[0]
    except OSError:
        return "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench-out"))
    ap.add_argument("--n-train", type=int, default=2400)
    ap.add_argument("--n-val", type=int, default=100)
    ap.add_argument("--n-test", type=int, default=300)
    ap.add_argument("--size", type=int, nargs=2, default=(320, 200), metavar=("W", "H"))
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides KEY=VALUE")
    ap.add_argument("--workers", type=int, default=2, help="render workers")
    ap.add_argument("--latency-images", type=int, default=50)
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from satpose.config import apply_overrides, load_preset, parse_set
    from satpose.data.images import read_gray
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.inference.predict import Predictor
    from satpose.render import render_dataset
    from satpose.training.api import train
    from satpose.training.runtime import configure_process

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    size = tuple(args.size)
    report: dict = {"load_before": loadavg(), "cpu_count": os.cpu_count(), "size": size}
    print(f"load average before: {report['load_before']} ({os.cpu_count()} CPUs)")

    t0 = time.monotonic()
    kw = {"size": size, "workers": args.workers, "progress": False}
    train_root = render_dataset(
        out / "train_set",
        n_train=args.n_train,
        n_val=args.n_val,
        n_test=1,
        seed=101,
        layout="speedplus",
        **kw,
    )
    test_root = render_dataset(
        out / "test_synthetic", n_train=1, n_test=args.n_test, seed=202, layout="speed", **kw
    )
    lb_root = render_dataset(
        out / "test_lightbox",
        n_train=1,
        n_val=1,
        n_test=args.n_test,
        seed=303,
        layout="speedplus",
        **kw,
    )
    report["render_s"] = round(time.monotonic() - t0, 1)
    print(
        f"rendered {args.n_train}+{args.n_val} training, 2 x {args.n_test} test images "
        f"at {size[0]}x{size[1]} in {report['render_s']} s"
    )

    cfg = load_preset(args.preset)
    if args.set:
        cfg = apply_overrides(cfg, parse_set(args.set))
    run = out / "run"
    configure_process(cfg)  # the preset's torch threads (also for the latency below) and seeds
    t0 = time.monotonic()
    res = train(train_root, run, cfg, minutes=args.minutes, overwrite=True, progress=True)
    train_s = time.monotonic() - t0
    ips = res.steps * cfg.data.batch_size / train_s
    report.update(
        train_wall_s=round(train_s, 1),
        steps=res.steps,
        epochs_done=len(res.history),
        stopped_by=res.stopped_by or "finished",
        train_images_per_s=round(ips, 2),
        best_val_speed_score=res.best_score,
        best_epoch=res.best_epoch,
        nonfinite_skipped=res.nonfinite_skipped,
    )
    print(
        f"trained {res.steps} steps ({len(res.history)} validations) in {train_s:.0f} s: "
        f"{ips:.2f} training images/s (incl. validation), stopped by "
        f"{report['stopped_by']}; best validation SPEED score {res.best_score:.4f}"
    )

    def show(name: str, s: dict) -> dict:
        t2 = s["table2"]
        row = {
            "n": s["n"],
            "mean_iou": t2["mean_iou"],
            "median_iou": t2["median_iou"],
            "mean_rot_deg": t2["mean_rot_deg"],
            "median_rot_deg": t2["median_rot_deg"],
            "mean_t_m": t2["mean_t_m"],
            "median_t_m": t2["median_t_m"],
            "median_t_rel": s["median_t_rel"],
            "speed_score": s["speed_score"],
            "speedplus_score": s["speedplus_score"],
        }
        print(
            f"{name:28s} "
            + "  ".join(
                f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()
            )
        )
        return row

    print("\nscores (best model by validation SPEED score):")
    ev = evaluate_run(run, test_root, split="test", progress=False)
    report["synthetic_test"] = show("synthetic test (seed 202)", ev.summary)
    ev = evaluate_run(run, lb_root, domain="lightbox", progress=False)
    report["lightbox"] = show("lightbox", ev.summary)
    ev = evaluate_run(run, lb_root, domain="lightbox", hist_match=True, progress=False)
    report["lightbox_hist_match"] = show("lightbox + histogram match", ev.summary)

    from satpose.data.layout import Dataset

    ds = Dataset.open(test_root)
    sp = ds.split("test")
    imgs = [read_gray(sp.image_path(lb)) for lb in sp.labels[: args.latency_images]]
    pred = Predictor.from_run(run, camera=ds.camera)
    pred.predict(imgs[:2], batch_size=1)  # warm-up
    det_ms, pose_ms, wall = [], [], []
    for im in imgs:
        t = time.perf_counter()
        (p,) = pred.predict([im], batch_size=1)
        wall.append(1e3 * (time.perf_counter() - t))
        det_ms.append(p.timings["detector_ms"])
        pose_ms.append(p.timings["pose_ms"])
    report["latency_ms"] = {
        "detector_median": float(np.median(det_ms)),
        "pose_median": float(np.median(pose_ms)),
        "total_median": float(np.median(wall)),
        "total_mean": float(np.mean(wall)),
        "threads": torch.get_num_threads(),
    }
    lat = report["latency_ms"]
    print(
        f"\nlatency at batch 1 ({len(imgs)} images, {lat['threads']} torch thread(s)): "
        f"detector {lat['detector_median']:.1f} ms + pose {lat['pose_median']:.1f} ms, "
        f"total median {lat['total_median']:.1f} ms"
    )
    report["load_after"] = loadavg()
    print(f"load average after: {report['load_after']}")
    (out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
