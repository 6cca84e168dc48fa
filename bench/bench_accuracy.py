"""Accuracy benchmark of the attitude issue: every pose method on the same test images.

1. renders (once, kept in ``--data``) a training set of ``--n-train`` images and a test
   set of ``--n-test`` images with a seed used for nothing else, SPEED layout, at
   ``--size``, poses following SPEED's distribution;
2. scores the shipped model ``--shipped`` (no training) when it is installed;
3. trains the quick preset for ``--minutes`` from the shipped model (the demo's
   fine-tune) and, with ``--from-scratch``, from random weights;
4. prints, for each of those, one row per method (dual-channel transformer,
   keypoints + PnP, fused): median rotation error, median relative translation
   error, the share of flips (rotation error over 90 deg), mean / median IoU;
5. prints where a training step's CPU time goes (image decode, crop, augmentation,
   detector input, forward, backward), measured on the same data.

``--curve 15,60,150`` trains from random weights in one run folder that resumes, and
scores it after each of those cumulative minutes: a from-scratch learning curve.
Prints numbers (and writes OUT/accuracy.json); nothing is asserted.

    python bench/bench_accuracy.py --minutes 15
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

METHOD_LABELS = {
    "transformer": "dual transformer (paper)",
    "keypoints": "keypoints + PnP",
    "fused": "fused",
}


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ")[0]
    except OSError:
        return "n/a"


def render_sets(args) -> Path:
    # torch (through triton) imported after an OpenGL context in one process crashes
    # Mesa's llvmpipe; imported first it does not
    import torch._dynamo  # noqa: F401

    from satpose.render import render_dataset

    root = args.data
    if not (root / "test.json").is_file():
        render_dataset(
            root,
            n_train=args.n_train,
            n_test=args.n_test,
            layout="speed",
            size=tuple(args.size),
            seed=args.seed,
            workers=args.workers,
        )
    return root


def method_rows(summary: dict) -> dict[str, dict]:
    """Per method: the numbers of the issue's table (and IoU, shared by all methods)."""
    methods = summary.get("methods") or {"transformer": summary}
    t2 = summary["table2"]
    out = {}
    for name, s in methods.items():
        out[name] = {
            "median_rot_deg": s["table2"]["median_rot_deg"],
            "median_t_rel": s["median_t_rel"],
            "share_rot_over_90": s.get("share_rot_over_90"),
            "mean_iou": t2["mean_iou"],
            "median_iou": t2["median_iou"],
        }
        if "n_found" in s:  # keypoints + PnP: over the images where it found a pose
            out[name]["n_found"] = f"{s['n_found']}/{s['n_images']}"
    return out


def fmt(v, pct: bool = False, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{100 * v:.{digits}f} %" if pct else f"{v:.{digits}f}"


def print_table(title: str, rows: dict[str, dict]) -> None:
    print(f"\n{title}")
    head = ("method", "median rot", "median t rel", "rot > 90", "IoU mean/med")
    print(f"{head[0]:<26} {head[1]:>11} {head[2]:>13} {head[3]:>9} {head[4]:>14}")
    for name, r in rows.items():
        iou = f"{fmt(r['mean_iou'], digits=3)}/{fmt(r['median_iou'], digits=3)}"
        flips = fmt(r["share_rot_over_90"], pct=True, digits=1)
        found = f"  (on {r['n_found']} images with a PnP pose)" if "n_found" in r else ""
        print(
            f"{METHOD_LABELS.get(name, name):<26} {fmt(r['median_rot_deg']):>7} deg "
            f"{fmt(r['median_t_rel'], pct=True):>13} {flips:>9} {iou:>14}{found}"
        )


def step_time_split(cfg, data: Path, n: int = 32) -> dict[str, float]:
    """Milliseconds per training image in each part of a step, measured one by one
    on ``n`` training images with the config's networks (one torch thread)."""
    import numpy as np
    import torch

    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.data.preprocess import to_float
    from satpose.geometry import apply_crop, crop_window, detector_input
    from satpose.model import create_detector, create_pose_net
    from satpose.training.torch_data import augment_crop

    ds = Dataset.open(data)
    sp = ds.split("train")
    labels = sp.labels[:n]
    rng = np.random.default_rng(0)
    t = dict.fromkeys(("decode", "crop", "augment", "detector input", "forward", "backward"), 0.0)
    crops, dets = [], []
    for lb in labels:
        t0 = time.perf_counter()
        img = read_gray(sp.image_path(lb))
        t1 = time.perf_counter()
        box = label_box_at(lb, ds.camera, (img.shape[1], img.shape[0]))
        c = crop_window(box, cfg.crop_wh, scale=cfg.data.crop_scale, jitter=(0.1, 0.2), rng=rng)
        patch = apply_crop(img, c)
        t2 = time.perf_counter()
        crops.append(augment_crop(patch, cfg.data.augment, rng))
        t3 = time.perf_counter()
        dets.append(detector_input(to_float(img), cfg.model.detector.input_size))
        t4 = time.perf_counter()
        t["decode"] += t1 - t0
        t["crop"] += t2 - t1
        t["augment"] += t3 - t2
        t["detector input"] += t4 - t3
    pose, det = create_pose_net(cfg.model.pose), create_detector(cfg.model.detector)
    x = torch.from_numpy(np.stack(crops))[:, None]
    xd = torch.from_numpy(np.stack(dets))[:, None]
    bs = cfg.data.batch_size
    for s in range(0, n, bs):
        t0 = time.perf_counter()
        out = pose(x[s : s + bs])
        box = det(xd[s : s + bs])  # a tensor, or the edge detector's tuple of logits
        parts = box if isinstance(box, tuple) else (box,)
        loss = sum(v.float().mean() for v in (*out.values(), *parts))
        t1 = time.perf_counter()
        loss.backward()
        t2 = time.perf_counter()
        t["forward"] += t1 - t0
        t["backward"] += t2 - t1
    return {k: 1e3 * v / n for k, v in t.items()}


def train_and_score(args, data: Path, name: str, overrides: dict, minutes: float) -> dict:
    from satpose.config import apply_overrides, load_preset
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.training.api import train
    from satpose.training.runtime import configure_process

    cfg = apply_overrides(load_preset("quick"), overrides)
    configure_process(cfg)
    run = args.out / name
    t0 = time.monotonic()
    res = train(data, run, cfg, minutes=minutes, progress=False)
    wall = time.monotonic() - t0
    ev = evaluate_run(run, data, split="test", progress=False)
    return {"steps": res.steps, "train_s": wall, "summary": ev.summary, "load": loadavg()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench-accuracy"))
    ap.add_argument("--data", type=Path, default=Path("bench-accuracy/data"))
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--n-test", type=int, default=100)
    ap.add_argument("--size", type=int, nargs=2, default=(960, 600), metavar=("W", "H"))
    ap.add_argument("--seed", type=int, default=4242, help="render seed (used for nothing else)")
    ap.add_argument("--workers", type=int, default=1, help="render workers")
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--shipped", default="tango-quick")
    ap.add_argument("--from-scratch", action="store_true", help="also train from random weights")
    ap.add_argument("--curve", default="", help="cumulative minutes, e.g. 15,60,150")
    args = ap.parse_args(argv)

    from satpose.config import load_preset
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.workflows.demo import fine_tune_overrides
    from satpose.zoo import shipped_models

    args.out.mkdir(parents=True, exist_ok=True)
    data = render_sets(args)
    print(f"data: {data} ({args.n_train} train, {args.n_test} test, seed {args.seed})")
    report: dict = {"load_before": loadavg()}
    if args.shipped in {m.name for m in shipped_models()}:
        ev = evaluate_run(
            args.shipped, data, split="test", out=args.out / "shipped", progress=False
        )
        report["shipped"] = {"summary": ev.summary}
        print_table(f"shipped model {args.shipped}, no training", method_rows(ev.summary))
        if args.minutes > 0:
            tune = fine_tune_overrides(args.shipped)  # as the demo fine-tunes
            r = train_and_score(args, data, "finetune", tune, args.minutes)
            report["finetune"] = r
            title = f"fine-tuned from {args.shipped} for {args.minutes:g} min ({r['steps']} steps)"
            print_table(title, method_rows(r["summary"]))
    else:
        print(f"\nshipped model {args.shipped!r} is not installed: skipped")
    if args.from_scratch and args.minutes > 0:
        r = train_and_score(args, data, "scratch", {}, args.minutes)
        report["scratch"] = r
        title = f"from random weights, {args.minutes:g} min ({r['steps']} steps)"
        print_table(title, method_rows(r["summary"]))
    if args.curve:
        report["curve"] = []
        long = {"runtime.fit_to_minutes": False, "runtime.minutes": None, "optim.epochs": 200}
        done = 0.0  # the run resumes: each call trains the minutes up to the next mark
        for m in [float(v) for v in args.curve.split(",")]:
            r = train_and_score(args, data, "curve", long, m - done)
            done = m
            r["minutes"] = m
            report["curve"].append(r)
            print_table(
                f"from random weights after {m:g} min ({r['steps']} steps)",
                method_rows(r["summary"]),
            )
    split = step_time_split(load_preset("quick"), data)
    report["step_ms_per_image"] = split
    total = sum(split.values())
    print("\nCPU time of a training step, per image (ms):")
    for k, v in split.items():
        print(f"  {k:<15} {v:7.2f}  ({100 * v / total:4.1f} %)")
    report["load_after"] = loadavg()
    print(f"\nload average before {report['load_before']}, after {report['load_after']}")
    (args.out / "accuracy.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
