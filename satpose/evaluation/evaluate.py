"""``satpose evaluate``: score a trained run on a labelled split.

Runs the same detector + crop + pose path as ``satpose predict`` on every image,
then the paper's Table II (mean / median IoU, rotation error in degrees,
translation error in metres), the SPEED 2019 and SPEED+ scores and per-image
results, in the layouts of :mod:`satpose.metrics` (``per_image.csv``,
``metrics.json``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from satpose.errors import SatposeError

#: Splits tried, in order, when none is named.
DEFAULT_SPLITS = ("test", "synthetic/validation", "validation", "val")


@dataclass
class EvalResult:
    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    out_dir: Path | None
    split: str


def choose_split(ds, split: str | None, domain: str | None) -> str:
    """The split to score: ``split``, else ``<domain>/test``, else the first of
    :data:`DEFAULT_SPLITS` whose labels carry poses."""
    if split is not None:
        return ds.resolve(split if domain is None else f"{domain}/{split}")
    if domain is not None:
        return ds.resolve(f"{domain}/test")
    for name in DEFAULT_SPLITS:
        try:
            full = ds.resolve(name)
        except SatposeError:
            continue
        if any(lb.has_pose for lb in ds.split(full).labels):
            return full
    raise SatposeError(f"{ds.root}: no labelled test or validation split; name one with --split")


def train_matcher(run: Path):
    """The histogram matcher onto the run's training images (``--hist-match``)."""
    from satpose.data.preprocess import HistogramMatcher

    path = Path(run) / "train_histogram.json"
    try:
        return HistogramMatcher.from_dict(json.loads(path.read_text()))
    except OSError:
        raise SatposeError(f"{path}: missing (the run predates histogram records)") from None
    except (ValueError, KeyError, TypeError) as e:
        raise SatposeError(f"{path}: not a histogram record ({e})") from None


def evaluate_run(
    run: Path,
    data: Path,
    *,
    split: str | None = None,
    domain: str | None = None,
    hist_match: bool = False,
    out: Path | None = None,
    device: str = "cpu",
    batch_size: int = 16,
    progress: bool = True,
    write: bool = True,
) -> EvalResult:
    """Score run ``run`` on a split of dataset ``data``; writes ``per_image.csv`` and
    ``metrics.json`` under ``out`` (default ``RUN/eval/<split>/``)."""
    from tqdm.auto import tqdm

    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.labels import atomic_write_text
    from satpose.data.layout import Dataset
    from satpose.inference.predict import Predictor
    from satpose.metrics import per_image_table, summarize, write_per_image_csv

    run, data = Path(run), Path(data)
    ds = Dataset.open(data)
    name = choose_split(ds, split, domain)
    sp = ds.split(name)
    labels = [lb for lb in sp.labels if lb.has_pose]
    if not labels:
        raise SatposeError(f"{sp.label_file}: no poses to score against")
    matcher = train_matcher(run) if hist_match else None
    pred = Predictor.from_run(run, device=device, camera=ds.camera, matcher=matcher)
    q, r, box, gt_box, ms = [], [], [], [], []
    with tqdm(total=len(labels), desc=f"evaluate {name}", disable=not progress) as bar:
        for s in range(0, len(labels), batch_size):
            chunk = labels[s : s + batch_size]
            imgs = [read_gray(sp.image_path(lb)) for lb in chunk]
            for p in pred.predict(imgs, batch_size=batch_size):
                q.append(p.q)
                r.append(p.r)
                box.append(p.box)
                ms.append(p.timings["detector_ms"] + p.timings["pose_ms"])
            for lb, im in zip(chunk, imgs, strict=True):
                gt_box.append(label_box_at(lb, ds.camera, (im.shape[1], im.shape[0])))
            bar.update(len(chunk))
    rows = per_image_table(
        [lb.filename for lb in labels],
        np.stack(q),
        np.stack(r),
        np.stack([lb.q for lb in labels]),
        np.stack([lb.r for lb in labels]),
        np.stack(box),
        np.stack(gt_box),
    )
    summary = summarize(rows, split=name, dataset=str(data))
    summary["hist_match"] = bool(hist_match)
    summary["mean_ms_per_image"] = float(np.mean(ms))
    out_dir = None
    if write:
        out_dir = Path(out) if out is not None else run / "eval" / name.replace("/", "_")
        write_per_image_csv(out_dir / "per_image.csv", rows)
        atomic_write_text(out_dir / "metrics.json", json.dumps(summary, indent=2) + "\n")
    return EvalResult(summary, rows, out_dir, name)
