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
from satpose.training.networks import LossHook
from satpose.training.runtime import seeded_rng
from satpose.training.trainer import Trainer, TrainingDiverged, TrainResult

__all__ = ["TrainResult", "TrainingDiverged", "train", "train_run"]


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


def train_run(
    data: Path,
    out: Path,
    cfg: TrainConfig,
    *,
    minutes: float | None = None,
    resume: bool = True,
    overwrite: bool = False,
    progress: bool = True,
    loss_hook: LossHook | None = None,
    skip_bad_images: bool = False,
) -> TrainResult:
    """Train detector + pose network on dataset ``data`` into run folder ``out``.

    Torch's, NumPy's and Python's global generators are seeded from ``cfg.seed`` for
    the run and given back as they were (:func:`~satpose.training.runtime.seeded_rng`);
    thread counts are the caller's (:func:`~satpose.training.runtime.configure_process`).
    ``loss_hook(step, loss) -> loss`` (tests only) may replace a batch's loss. Bad
    images end the run before its first step, or are left out with ``skip_bad_images``.
    The run folder is locked meanwhile: a second run into it is refused.
    """
    from contextlib import nullcontext

    from satpose.locks import folder_lock

    with seeded_rng(cfg.seed):
        trainer = Trainer(
            data,
            out,
            cfg,
            minutes=minutes,
            progress=progress,
            loss_hook=loss_hook,
            skip_bad_images=skip_bad_images,
        )
        main = trainer.info.is_main  # only rank 0 writes the run folder
        with folder_lock(out, "training into", part="train") if main else nullcontext():
            trainer.setup(resume=resume, overwrite=overwrite)
            return trainer.fit()
