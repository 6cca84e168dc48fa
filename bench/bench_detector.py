"""Detector benchmark: a preset trained from random weights, then the detector scored.

1. renders a SPEED-layout training set (``--n-train`` images, seed ``--train-seed``)
   and a test set of another seed (``--n-test``, seed ``--test-seed``) at ``--size``
   (or uses ``--train-data`` / ``--test-data``);
2. trains the preset (detector and pose network together, ``--minutes``, the
   schedule fitted to them as the preset says), sampling the load average;
3. scores the best model on the test set: mean / median IoU, the share of boxes
   with IoU under 0.5, the coarse (whole-image) pass alone, by background and by
   object size (``satpose evaluate``'s groups), against the issue's targets;
4. runs the pipeline on images without a spacecraft (dark noise, and the Earth test
   images with the spacecraft painted over by the background beside it): the share
   flagged, against the share of the test images flagged.

``--model RUN_OR_NAME`` skips 1-2 and scores that run folder or shipped model (the
issue's shipped-model column: ``--model tango-quick``).

Prints the tables and writes OUT/bench.json; nothing is asserted.

    python bench/bench_detector.py --out /tmp/satpose-bench-detector
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

#: The issue's targets: (key, label, from random weights in the budget, shipped model,
#: "min" when higher is better).
TARGETS = (
    ("median_iou", "median IoU", 0.90, 0.95, "min"),
    ("mean_iou", "mean IoU", 0.85, 0.92, "min"),
    ("share_iou_under_half", "images with IoU < 0.5", 0.03, 0.01, "max"),
    ("earth_median_iou", "median IoU, Earth background", 0.85, 0.92, "min"),
)


def loadavg() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages (as ``uptime`` prints them)."""
    return os.getloadavg()


class LoadSampler:
    """The 1-minute load average every ``every`` seconds in a background thread."""

    def __init__(self, every: float = 30.0) -> None:
        self.every, self.samples = every, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            self.samples.append(loadavg()[0])

    def __enter__(self) -> LoadSampler:
        self.samples.append(loadavg()[0])
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.samples.append(loadavg()[0])


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def render_sets(args, *, train: bool = True) -> tuple[Path | None, Path]:
    """The training (None when not ``train``) and test sets (rendered unless given)."""
    from satpose.render import render_dataset

    kw = {"size": _size(args.size), "workers": args.workers, "layout": "speed", "progress": False}
    train_root, test_root = args.train_data, args.test_data
    t0 = time.monotonic()
    if train_root is None and train:
        train_root = render_dataset(
            args.out / "train_set", n_train=args.n_train, n_test=1, seed=args.train_seed, **kw
        )
    if test_root is None:
        test_root = render_dataset(
            args.out / "test_set", n_train=1, n_test=args.n_test, seed=args.test_seed, **kw
        )
    print(f"data: train {train_root}, test {test_root} ({time.monotonic() - t0:.0f} s)")
    return (Path(train_root) if train_root else None), Path(test_root)


def without_spacecraft(test_root: Path, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` dark noise images and up to ``n`` Earth test images with the true box
    (grown by a quarter) covered by the image beside it: no spacecraft in either."""
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset

    ds = Dataset.open(test_root)
    sp = ds.split("test")
    w, h = ds.camera.size
    rng = np.random.default_rng(seed)
    out = [rng.normal(6.0, 2.0, (h, w)).clip(0, 255).astype(np.uint8) for _ in range(n)]
    earth = [lb for lb in sp.labels if lb.extra.get("background") == "earth"][:n]
    for lb in earth:
        img = read_gray(sp.image_path(lb)).copy()
        x0, y0, x1, y1 = np.asarray(lb.extra["bbox"], float)
        gx, gy = 0.125 * (x1 - x0) + 2, 0.125 * (y1 - y0) + 2
        c0, r0 = int(max(0, x0 - gx)), int(max(0, y0 - gy))
        c1, r1 = int(min(w, x1 + gx + 1)), int(min(h, y1 + gy + 1))
        bw = c1 - c0
        src = c0 - bw if c0 - bw >= 0 else c1  # the same-sized strip left (or right) of it
        if src + bw <= w:
            img[r0:r1, c0:c1] = img[r0:r1, src : src + bw]
            out.append(img)
    return out


def score_table(
    summary: dict, coarse: float | None, *, shipped_model: bool = False
) -> list[tuple[str, str, ...]]:
    """The issue's table: measured value, target from random weights, shipped target,
    and whether the target of the column that applies is met (``shipped_model``: a
    model scored without training, against the shipped column)."""
    from satpose.metrics import format_number

    t2 = summary["table2"]
    earth = (summary.get("by_background") or {}).get("earth", {}).get("table2", {})
    got = {
        "median_iou": t2["median_iou"],
        "mean_iou": t2["mean_iou"],
        "share_iou_under_half": summary["share_iou_under_half"],
        "earth_median_iou": earth.get("median_iou"),
    }
    rows = []
    for key, label, scratch, shipped, kind in TARGETS:
        v = got[key]
        goal = shipped if shipped_model else scratch
        met = v is not None and (v >= goal if kind == "min" else v <= goal)
        sign = ">=" if kind == "min" else "<="
        rows.append((label, format_number(v, 4), f"{sign} {scratch}", f"{sign} {shipped}",
                     "met" if met else "not met"))  # fmt: skip
    rows.append(("mean IoU, coarse pass alone", format_number(coarse, 4), "", "", ""))
    pb = summary.get("pose_box")
    if pb is not None:
        # not the detector's: the keypoints projected under the PnP pose, the
        # detector's box where PnP found none (model.pose.keypoints; docs/model.md)
        for key, label in (("median_iou", "median"), ("mean_iou", "mean")):
            rows.append((f"{label} IoU, box of the pose", format_number(pb[key], 4), "", "", ""))
        rows.append(
            ("IoU < 0.5, box of the pose", format_number(pb["share_iou_under_half"], 4), "", "", "")
        )
    return rows


def print_table(headers: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(str(r[i])) for r in [headers, *rows]) for i in range(len(headers))]
    for r in [headers, tuple("-" * w for w in widths), *rows]:
        print("  ".join(str(c).ljust(widths[i]) for i, c in enumerate(r)))


def flag_rates(run: Path, test_root: Path, blanks: list[np.ndarray]) -> dict:
    """Shares of flagged images: without a spacecraft, and among the test images."""
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.inference.predict import Predictor

    pred = Predictor.from_run(run)
    sp = Dataset.open(test_root).split("test")
    test = pred.predict([read_gray(sp.image_path(lb)) for lb in sp.labels])
    empty = pred.predict(blanks)
    conf = np.array([p.confidence for p in test])
    return {
        "n_without_spacecraft": len(empty),
        "flagged_without_spacecraft": float(np.mean([p.flagged for p in empty])),
        "flagged_test": float(np.mean([p.flagged for p in test])),
        "median_confidence_test": float(np.nanmedian(conf)) if np.isfinite(conf).any() else None,
        "median_confidence_without": float(np.nanmedian([p.confidence for p in empty]))
        if np.isfinite([p.confidence for p in empty]).any()
        else None,
    }


def train_preset(args, train_root: Path, report: dict) -> Path:
    """Train the preset (with ``--set``) for ``--minutes``; returns the run folder."""
    from satpose.config import apply_overrides, load_preset, parse_set
    from satpose.training.api import train
    from satpose.training.runtime import configure_process

    cfg = load_preset(args.preset)
    if args.set:
        cfg = apply_overrides(cfg, parse_set(args.set))
    minutes = args.minutes if args.minutes is not None else cfg.runtime.minutes
    configure_process(cfg)
    run = args.out / "run"
    t0 = time.monotonic()
    with LoadSampler() as load:
        res = train(train_root, run, cfg, minutes=minutes, overwrite=True, progress=False)
    train_s = time.monotonic() - t0
    report["train"] = {
        "wall_s": round(train_s, 1),
        "steps": res.steps,
        "batch_size": cfg.data.batch_size,
        "validations": len(res.history),
        "stopped_by": res.stopped_by or "finished",
        "best_epoch": res.best_epoch,
        "load_mean": float(np.mean(load.samples)),
        "load_max": float(np.max(load.samples)),
    }
    tr = report["train"]
    print(
        f"trained {tr['steps']} steps of {tr['batch_size']} in {train_s:.0f} s "
        f"({tr['stopped_by']}); 1-min load average during training: mean "
        f"{tr['load_mean']:.2f}, max {tr['load_max']:.2f} on {os.cpu_count()} CPUs"
    )
    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("bench-detector"))
    ap.add_argument("--train-data", type=Path, default=None, help="an existing training set")
    ap.add_argument("--test-data", type=Path, default=None, help="an existing test set")
    ap.add_argument("--n-train", type=int, default=2000)
    ap.add_argument("--n-test", type=int, default=200)
    ap.add_argument("--train-seed", type=int, default=1201)
    ap.add_argument("--test-seed", type=int, default=1301)
    ap.add_argument("--size", default="960x600", help="WIDTHxHEIGHT")
    ap.add_argument("--workers", type=int, default=2, help="render workers")
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--minutes", type=float, default=None, help="default: the preset's")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides KEY=VALUE")
    ap.add_argument("--model", default=None, help="score this run or shipped model, no training")
    ap.add_argument("--blank", type=int, default=20, help="images without a spacecraft, per kind")
    args = ap.parse_args(argv)

    from satpose.evaluation.evaluate import evaluate_run
    from satpose.metrics import format_groups

    args.out.mkdir(parents=True, exist_ok=True)
    report: dict = {"load_before": loadavg(), "cpu_count": os.cpu_count(), "args": vars(args)}
    print("load average before (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*loadavg()))
    if args.model is not None:
        from satpose.zoo import resolve_run

        _, test_root = render_sets(args, train=False)
        run = resolve_run(args.model)
        report["model"] = str(args.model)
        print(f"scoring {args.model} (no training)")
    else:
        train_root, test_root = render_sets(args)
        run = train_preset(args, train_root, report)
    ev = evaluate_run(run, test_root, split="test", progress=False)
    s = ev.summary
    report["summary"] = s
    print(f"\ndetector on {s['n']} test images (seed {args.test_seed}), best model:")
    print_table(
        ("metric", "measured", "target (budget)", "target (shipped)", ""),
        score_table(s, s.get("mean_iou_coarse"), shipped_model=args.model is not None),
    )
    print(f"\nby background and by object size:\n{format_groups(s)}")
    blanks = without_spacecraft(test_root, args.blank)
    report["flags"] = flag_rates(run, test_root, blanks)
    f = report["flags"]
    print(
        f"\nflagged: {f['flagged_without_spacecraft']:.1%} of {f['n_without_spacecraft']} "
        f"images without a spacecraft, {f['flagged_test']:.1%} of the test images "
        f"(median confidence {f['median_confidence_without']} / {f['median_confidence_test']})"
    )
    report["load_after"] = loadavg()
    print("load average after (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*loadavg()))
    (args.out / "bench.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    print(f"wrote {args.out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
