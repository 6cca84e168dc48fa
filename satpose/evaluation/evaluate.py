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

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text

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
    from satpose.data.layout import Dataset
    from satpose.evaluation.evaluator import evaluate_labels
    from satpose.inference.predict import train_matcher
    from satpose.inference.torch_backend import load_run
    from satpose.metrics import write_per_image_csv

    run, data = Path(run), Path(data)
    ds = Dataset.open(data)
    name = choose_split(ds, split, domain)
    sp = ds.split(name)
    labels = [lb for lb in sp.labels if lb.has_pose]
    if not labels:
        raise SatposeError(f"{sp.label_file}: no poses to score against")
    matcher = train_matcher(run) if hist_match else None  # before loading the networks
    pipe, _, _ = load_run(run, device)
    summary, rows = evaluate_labels(
        pipe,
        labels,
        sp,
        ds.camera,
        None,
        device,
        matcher,
        batch_size=batch_size,
        progress=progress,
        desc=f"evaluate {name}",
    )
    summary["split"], summary["dataset"] = name, str(data)
    summary["hist_match"] = bool(hist_match)
    out_dir = None
    if write:
        out_dir = Path(out) if out is not None else run / "eval" / name.replace("/", "_")
        write_per_image_csv(out_dir / "per_image.csv", rows)
        atomic_write_text(out_dir / "metrics.json", json.dumps(summary, indent=2) + "\n")
    return EvalResult(summary, rows, out_dir, name)
