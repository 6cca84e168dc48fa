"""A study's worst-case duration, printed before its first trial.

A trial of the train objective trains for at most its budget (``objective.minutes``,
``--trial-minutes``, else the training config's ``runtime.minutes``); set-up and the
validation after the cap come on top, measured from the study's finished trials once
there are some. A python objective has no budget.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from satpose.tune.config import TrainObjective, TuneConfig

if TYPE_CHECKING:
    from satpose.config import TrainConfig


def trial_minutes(cfg: TuneConfig, base: TrainConfig | None) -> float | None:
    """Each trial's training cap in minutes (None: no cap, or a python objective)."""
    obj = cfg.objective
    if not isinstance(obj, TrainObjective):
        return None
    if obj.minutes is not None:
        return obj.minutes
    return base.runtime.minutes if base is not None else None


def duration(seconds: float) -> str:
    """``9 h 20 min``, ``45 min``, ``1 min 40 s``, ``30 s``."""
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 600 and s % 60:
        return f"{s // 60} min {s % 60} s"
    h, m = divmod(round(s / 60), 60)
    return f"{h} h {m} min" if h and m else f"{h} h" if h else f"{m} min"


def worst_case(
    cfg: TuneConfig,
    base: TrainConfig | None,
    trials_left: int,
    finished_seconds: list[float],
) -> str:
    """The line printed before the first trial: ``trials_left`` x the per-trial budget,
    plus the largest overrun (set-up, validation) of the finished trials, which took
    ``finished_seconds``; the total is for one worker (several share it)."""
    minutes = trial_minutes(cfg, base)
    n, trials = trials_left, "trial" if trials_left == 1 else "trials"
    if minutes is None:
        took = ""
        if finished_seconds:
            took = f"; finished trials took up to {duration(max(finished_seconds))}"
        if isinstance(cfg.objective, TrainObjective):
            why = "no per-trial budget: set --trial-minutes M or objective.minutes"
            return f"worst case: unbounded, {n} {trials} with {why}{took}"
        return f"worst case: not known, {n} {trials} of a python objective (no budget){took}"
    line = f"worst case: {n} {trials} x {minutes:g} min = {duration(n * 60 * minutes)} of training"
    if not finished_seconds:
        return (
            f"{line}, plus each trial's set-up and last validation (not measured yet); "
            "one worker; --trial-minutes M sets the cap"
        )
    over = max(0.0, max(finished_seconds) - 60 * minutes)
    total = duration(n * (60 * minutes + over))
    return (
        f"{line}, plus up to {duration(over)} a trial for set-up and validation (measured "
        f"over {len(finished_seconds)} finished trials): {total} with one worker"
    )
