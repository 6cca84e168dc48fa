"""The Python entry point for training (used by ``satpose train`` and the tuner).

::

    from satpose.config import apply_overrides, load_preset
    from satpose.training import api, runtime

    cfg = apply_overrides(load_preset("quick"), {"optim.lr": 1e-3})
    runtime.configure_process(cfg)  # the program's threads and global seeds
    result = api.train(Path("data/speed"), Path("runs/r1"), cfg)
    result.best_score, result.best_epoch

``train`` leaves the caller's process as it was (thread counts, global generators;
under ``torchrun`` it joins the process group); process-wide settings are the
program's, through :func:`satpose.training.runtime.configure_process`.
"""

from __future__ import annotations

import math
from pathlib import Path

from satpose.config import TrainConfig
from satpose.training.trainer import TrainingDiverged, TrainResult, train_run

__all__ = ["TrainResult", "TrainingDiverged", "train"]


def train(
    data: Path,
    out: Path,
    config: TrainConfig,
    *,
    minutes: float | None = None,
    resume: bool = True,
    overwrite: bool = False,
    progress: bool = True,
    skip_bad_images: bool = False,
) -> TrainResult:
    """Train the detector and the pose network on dataset ``data`` into ``out``.

    Returns the best validation SPEED score (lower is better), its epoch, the
    per-epoch history and the run folder. ``minutes`` caps the wall time (stops with
    a checkpoint; ``resume=True`` continues it later). Raises
    :class:`~satpose.errors.SatposeError` for bad input and :class:`TrainingDiverged`
    (a SatposeError) when the run produced no finite validation score or too many
    non-finite batches. Every image is checked before the first step: bad ones are
    one SatposeError listing them, or are left out with ``skip_bad_images``.
    """
    result = train_run(
        Path(data),
        Path(out),
        config,
        minutes=minutes,
        resume=resume,
        overwrite=overwrite,
        progress=progress,
        skip_bad_images=skip_bad_images,
    )
    if not math.isfinite(result.best_score):
        raise TrainingDiverged(f"{out}: training produced no finite validation SPEED score")
    return result
