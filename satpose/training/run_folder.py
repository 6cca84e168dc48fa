"""The run folder: what a run writes, checking a folder before training, ``--overwrite``.

::

    RUN/config.yaml            the full resolved config
    RUN/dataset.json           dataset path, layout, camera, splits used
    RUN/spacecraft.json        the object the networks are for (the dataset's)
    RUN/train_histogram.json   mean gray-level CDF of training images
    RUN/checkpoints/last.ckpt  the full training state (satpose.training.checkpoint)
    RUN/pose.safetensors       best pose network (validation SPEED score)
    RUN/detector.safetensors   best detector (validation mean IoU)
    RUN/history.csv            one row per validation (HISTORY_COLUMNS)
    RUN/tb/                    TensorBoard logs

Only rank 0 writes; every file is written atomically.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from satpose.config import TrainConfig, load_config
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text
from satpose.locks import entries
from satpose.spacecraft import Spacecraft, check_same_spacecraft, read_spacecraft
from satpose.spacecraft import write_spacecraft as _write_spacecraft
from satpose.training import checkpoint as ckpt

CKPT_NAME = "checkpoints/last.ckpt"
HISTORY_COLUMNS = (
    "epoch",
    "step",
    "lr",
    "loss",
    "pose_loss",
    "detector_loss",
    "nonfinite_skipped",
    "val_speed_score",
    "val_speedplus_score",
    "val_mean_iou",
    "val_mean_iou_coarse",
    "val_median_rot_deg",
    "val_median_t_rel",
    "val_mean_t_m",
    "val_share_rot_over_90",
    "val_median_rot_deg_transformer",  # each pose method alone (a network with both
    "val_median_rot_deg_keypoints",  # heads reports the fused pose above)
    "val_kp_median_px",  # crop datasets: the keypoints' median error (crop pixels)
    "val_pnp_share",  # and the share of crops with a PnP pose
    "time_s",  # seconds since the run began, earlier (resumed) invocations included
)

#: What a run writes (and ``--overwrite`` removes); nothing else in the folder is touched.
RUN_OUTPUTS = (
    CKPT_NAME,
    "pose.safetensors",
    "detector.safetensors",
    "history.csv",
    "train_histogram.json",
    "tb",
    "eval",
    "mined.json",
)


def _config_core(cfg: TrainConfig) -> dict:
    """The config without the runtime section (which may change on resume)."""
    d = cfg.to_dict()
    d.pop("runtime", None)
    return d


def for_spacecraft(cfg: TrainConfig, spacecraft: Spacecraft) -> TrainConfig:
    """``cfg`` with the pose network's keypoint heatmaps one per keypoint of
    ``spacecraft`` (``model.pose.keypoints.n_keypoints``); ``cfg`` itself when it has
    that many already."""
    if cfg.model.pose.keypoints.n_keypoints == spacecraft.n_keypoints:
        return cfg
    from satpose.config import apply_overrides

    return apply_overrides(cfg, {"model.pose.keypoints.n_keypoints": spacecraft.n_keypoints})


def prepare_run_dir(
    out: Path,
    cfg: TrainConfig,
    *,
    resume: bool,
    overwrite: bool,
    spacecraft: Spacecraft | None = None,
    data: Path | None = None,
) -> bool:
    """Check ``out`` for a previous run; returns True when training resumes from it.
    Resuming with ``data`` of another ``spacecraft`` than the run's is a SatposeError
    naming ``data``."""
    out = Path(out)
    last = out / CKPT_NAME
    cfg_file = out / "config.yaml"
    if not out.exists() or not entries(out):
        return False
    if not cfg_file.is_file():
        raise SatposeError(f"{out}: folder exists and is not a satpose run (use another --out)")
    if overwrite:
        clear_run(out)
        return False
    if not resume:
        raise SatposeError(f"{out}: a run already exists here (use --resume or --overwrite)")
    if spacecraft is not None:
        what = f"{data} (resuming {out})" if data is not None else str(out)
        check_same_spacecraft(read_spacecraft(out), spacecraft, what=what)
    old = load_config(cfg_file)
    if _config_core(old) != _config_core(cfg):
        raise SatposeError(
            f"{out}: the run there has a different config (use --overwrite or another --out)"
        )
    if not last.is_file():
        return False
    state = ckpt.load_state(last)
    if state.get("finished"):
        raise SatposeError(f"{out}: this run has finished (use --overwrite to train it again)")
    return True


def clear_run(out: Path) -> None:
    """Remove a previous run's outputs from ``out`` (``--overwrite``)."""
    for name in RUN_OUTPUTS:
        p = Path(out) / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def build_train_histogram(
    paths: Sequence[Path], read: Callable[[Path], np.ndarray]
) -> dict[str, Any]:
    """Mean CDF of a sample of training images (``evaluate --hist-match`` maps test
    images onto it)."""
    from satpose.data.preprocess import HistogramMatcher

    return HistogramMatcher.from_images(read(p) for p in paths).to_dict()


def write_run_records(
    out: Path,
    cfg: TrainConfig,
    dataset: dict[str, Any],
    train_images: Sequence[Path],
    read: Callable[[Path], np.ndarray],
    spacecraft: Spacecraft | None = None,
) -> None:
    """``config.yaml``, ``dataset.json`` (the record ``dataset``),
    ``train_histogram.json`` (from ``train_images``, read with ``read``) and
    ``spacecraft.json`` (``spacecraft``, when given)."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.yaml", cfg.to_yaml())
    if spacecraft is not None:
        _write_spacecraft(out, spacecraft)
    atomic_write_text(out / "dataset.json", json.dumps(dataset, indent=2) + "\n")
    hist = build_train_histogram(train_images, read)
    atomic_write_text(out / "train_histogram.json", json.dumps(hist) + "\n")


def write_history(path: Path, history: list[dict[str, Any]]) -> None:
    """``history.csv``: :data:`HISTORY_COLUMNS`, one row per validation (None: empty)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(HISTORY_COLUMNS)
    for row in history:
        w.writerow(["" if row.get(c) is None else row.get(c) for c in HISTORY_COLUMNS])
    atomic_write_text(path, buf.getvalue())


def log_validation(writer: Any, row: dict[str, Any], step: int) -> None:
    """A history row's losses and validation metrics as TensorBoard scalars
    (``val/...`` for the metrics)."""
    for k in HISTORY_COLUMNS[3:-1]:
        v = row[k]
        if v is not None and k != "nonfinite_skipped":
            writer.add_scalar(f"val/{k}" if k.startswith("val_") else k, v, step)
    writer.flush()


def history_row(
    epoch: int,
    step: int,
    lr: float,
    losses: Sequence[float],
    skipped: int,
    summary: dict[str, Any],
    time_s: float,
) -> dict[str, Any]:
    """One ``history.csv`` row: the epoch's mean ``(loss, pose_loss, detector_loss)``
    and the validation ``summary`` (:func:`satpose.metrics.summarize` keys, with
    ``mean_iou_coarse``)."""
    t2 = summary["table2"]
    methods = summary.get("methods") or {}

    def method_rot(name: str) -> float | None:
        return methods[name]["table2"]["median_rot_deg"] if name in methods else None

    return {
        "epoch": epoch,
        "step": step,
        "lr": lr,
        "loss": losses[0],
        "pose_loss": losses[1],
        "detector_loss": losses[2],
        "nonfinite_skipped": skipped,
        "val_speed_score": summary["speed_score"],
        "val_speedplus_score": summary["speedplus_score"],
        "val_mean_iou": t2["mean_iou"],
        "val_mean_iou_coarse": summary["mean_iou_coarse"],
        "val_median_rot_deg": t2["median_rot_deg"],
        "val_median_t_rel": summary["median_t_rel"],
        "val_mean_t_m": t2["mean_t_m"],
        "val_share_rot_over_90": summary.get("share_rot_over_90"),
        "val_median_rot_deg_transformer": method_rot("transformer"),
        "val_median_rot_deg_keypoints": method_rot("keypoints"),
        "val_kp_median_px": summary.get("kp_median_px"),
        "val_pnp_share": summary.get("pnp_share"),
        "time_s": time_s,
    }
