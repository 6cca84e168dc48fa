"""The optimiser and its learning-rate schedule, and fitting the schedule to a time budget.

:class:`WarmupCosine` is the learning-rate factor of a ``LambdaLR``; with
``runtime.fit_to_minutes``, :class:`BudgetFitter` says where the schedule must end
for the run to finish within its minutes, and the factor is refitted to end there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import torch

from satpose.config import TrainConfig
from satpose.training.distributed import DistInfo, all_reduce_sum


def make_optimizer(
    params: Iterable[torch.nn.Parameter],
    cfg: TrainConfig,
    extra: Iterable[tuple[Iterable[torch.nn.Parameter], float]] = (),
) -> torch.optim.Optimizer:
    """AdamW; no weight decay on biases and normalisation weights (1-D tensors).
    ``params`` learn at ``optim.lr``; each ``(params, lr)`` of ``extra`` at its own lr
    (the same schedule scales every group)."""
    o = cfg.optim
    groups = []
    for ps, lr in ((params, o.lr), *extra):
        decay, no_decay = [], []
        for p in ps:
            if p.requires_grad:
                (no_decay if p.ndim <= 1 else decay).append(p)
        groups += [
            {"params": decay, "weight_decay": o.weight_decay, "lr": lr},
            {"params": no_decay, "weight_decay": 0.0, "lr": lr},
        ]
    return torch.optim.AdamW(groups, lr=o.lr, betas=tuple(o.betas))


class WarmupCosine:
    """Learning-rate factor: linear warm-up, then cosine to ``min_lr_ratio`` (or flat).

    Its attributes are saved with the scheduler's state (LambdaLR keeps a callable
    object's ``__dict__``), so a refitted schedule resumes as it was."""

    def __init__(self, total_steps: int, warmup_fraction: float, min_ratio: float, kind: str):
        self.total = max(1, int(total_steps))
        self.warmup = int(round(warmup_fraction * self.total))
        self.min_ratio = float(min_ratio)
        self.kind = kind

    def refit(self, total_steps: int) -> None:
        """End the schedule at ``total_steps`` instead (warm-up kept, at most a quarter)."""
        self.total = max(1, int(total_steps))
        self.warmup = min(self.warmup, self.total // 4)

    def __call__(self, step: int) -> float:
        if self.warmup and step < self.warmup:
            return (step + 1) / self.warmup
        if self.kind == "constant":
            return 1.0
        p = min(1.0, (step - self.warmup) / max(1, self.total - self.warmup))
        return self.min_ratio + (1.0 - self.min_ratio) * 0.5 * (1.0 + math.cos(math.pi * p))


def make_scheduler(
    optimizer: torch.optim.Optimizer, total_steps: int, cfg: TrainConfig
) -> torch.optim.lr_scheduler.LambdaLR:
    """``optim.schedule`` over ``total_steps`` (:class:`WarmupCosine`)."""
    o = cfg.optim
    factor = WarmupCosine(total_steps, o.warmup_fraction, o.min_lr_ratio, o.schedule)
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


class BudgetFitter:
    """``runtime.fit_to_minutes``: the step at which the schedule must end for the run to
    finish within ``minutes``, re-estimated every ``EVERY`` steps from the measured time
    per training step and of the last validation. Rank 0 decides for every rank."""

    RESERVE = 0.05  # of the budget, for the final checkpoint and slack
    WARM = 3  # first steps not timed (worker start-up, allocations)
    FIRST, EVERY = 12, 25  # first fit after 12 timed steps, then every 25 steps

    def __init__(self, minutes: float, t_start: float, max_end: int, n_batches: int) -> None:
        self.budget = 60.0 * minutes * (1.0 - self.RESERVE)
        self.t_start, self.max_end, self.n_batches = t_start, max_end, n_batches
        self.train_s, self.timed, self.val_s = 0.0, 0, 0.0

    def add_step(self, seconds: float, step: int) -> None:
        if step > self.WARM:
            self.train_s += seconds
            self.timed += 1

    def add_validation(self, seconds: float) -> None:
        self.val_s = seconds

    def due(self) -> bool:
        return self.timed >= self.FIRST and (self.timed - self.FIRST) % self.EVERY == 0

    def end_step(self, step: int, info: DistInfo) -> int:
        per = self.train_s / max(1, self.timed)
        left = self.budget - (time.monotonic() - self.t_start)
        guess = step + left / per
        n_val = int(guess // self.n_batches) - step // self.n_batches + 1
        left -= n_val * self.val_s
        new = int(min(self.max_end, max(step + 1, step + left / per)))
        t = all_reduce_sum(torch.tensor([float(new) if info.is_main else 0.0]), info)
        return int(t.item())
