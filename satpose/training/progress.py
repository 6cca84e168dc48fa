"""Where a run stands: the counters saved in ``last.ckpt`` beside the weights, an
epoch's running losses, and what a finished (or stopped) run returns."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

#: the epoch of a fine-tune's validation before its first step (its starting weights)
START_EPOCH = -1


@dataclass
class TrainResult:
    """What a finished (or time-capped) run reached."""

    best_score: float
    best_epoch: int
    history: list[dict[str, Any]]
    run_dir: Path
    steps: int = 0
    nonfinite_skipped: int = 0
    finished: bool = True
    stopped_by: str = ""  # "", "minutes" or "max_steps"
    models: dict[str, torch.nn.Module] = field(default_factory=dict, repr=False)  # final

    @property
    def best_label(self) -> str:
        """Which validation kept the best weights, in words ("epoch 3", "the starting
        weights" of a fine-tune that no epoch beat)."""
        if not math.isfinite(self.best_score):
            return "no validation"
        return (
            "the starting weights"
            if self.best_epoch == START_EPOCH
            else f"epoch {self.best_epoch + 1}"
        )


@dataclass
class Progress:
    """Where a run stands; saved in ``last.ckpt`` under these field names."""

    epoch: int = 0
    batch_in_epoch: int = 0
    step: int = 0
    nonfinite_skipped: int = 0
    best_score: float = math.inf
    best_epoch: int = -1
    best_iou: float = -math.inf  # the detector's: best validation mean IoU
    # a fine-tune's validation of its starting weights, per image ("iou",
    # "score_speed"; a measure left out where it was not finite): what a later
    # validation must beat beyond noise to replace them (satpose.training.selection)
    start_values: dict[str, list[float]] | None = None
    history: list[dict[str, Any]] = field(default_factory=list)
    end_step: int = 0  # where the schedule ends (lowered by runtime.fit_to_minutes)
    fitted: bool = False  # end_step was fitted to the time budget
    # the current epoch's LossMeter, so that a resumed epoch's mean losses are the same
    loss_sums: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    loss_n: int = 0
    loss_n_pose: int | None = None  # batches that trained the pose network (None: loss_n)
    seconds: float = 0.0  # of the run's invocations up to this checkpoint (history's time_s)

    def state(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Progress:
        """From :meth:`state` (older checkpoints lack the loss fields: the defaults)."""
        p = cls(**{k: state[k] for k in cls.__dataclass_fields__ if k in state})
        p.history = list(p.history)
        return p


@dataclass
class LossMeter:
    """Sums of ``(loss, pose_loss, detector_loss)`` over an epoch's finite batches; a
    NaN pose loss marks a batch that did not train the pose network
    (``optim.pose_every``), left out of the pose loss's mean (``n_pose`` batches)."""

    sums: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    n: int = 0
    n_pose: int = 0

    def add(self, losses: tuple[float, float, float]) -> None:
        pose = not math.isnan(losses[1])
        values = (losses[0], losses[1] if pose else 0.0, losses[2])
        self.sums = [s + v for s, v in zip(self.sums, values, strict=True)]
        self.n += 1
        self.n_pose += int(pose)

    def means(self) -> list[float]:
        """Mean loss, pose loss (NaN without a pose batch) and detector loss."""
        pose = self.sums[1] / self.n_pose if self.n_pose else math.nan
        return [self.sums[0] / max(self.n, 1), pose, self.sums[2] / max(self.n, 1)]
