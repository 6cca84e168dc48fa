"""A run stopped mid-epoch and resumed writes the same history as an uninterrupted one:
the interrupted epoch's mean losses cover all its batches, not only those after the
resume (the epoch's loss sums are saved in last.ckpt)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.config import apply_overrides  # noqa: E402
from satpose.data.example import write_example_dataset  # noqa: E402


def _rows(run: Path) -> list[dict]:
    rows = list(csv.DictReader((run / "history.csv").open()))
    return [{k: v for k, v in r.items() if k != "time_s"} for r in rows]


class _Clock:
    """A stand-in for the trainer's ``time`` module: each reading 1 s after the last."""

    def __init__(self) -> None:
        self.t = 0.0

    def monotonic(self) -> float:
        self.t += 1.0
        return self.t


def test_history_of_a_resumed_epoch_is_the_uninterrupted_one(tmp_path, tiny_config, monkeypatch):
    from satpose.training import trainer
    from satpose.training.api import train_run

    data = write_example_dataset(
        tmp_path / "ds", layout="speedplus", n_train=6, n_test=2, size=(128, 80)
    )
    cfg = tiny_config(**{"optim.epochs": 1})  # one epoch of 3 batches
    train_run(data, tmp_path / "a", cfg, progress=False)
    part = apply_overrides(cfg, {"runtime.max_steps": 2})
    assert train_run(data, tmp_path / "b", part, progress=False).stopped_by == "max_steps"
    from satpose.training import checkpoint as ckpt

    last = tmp_path / "b" / "checkpoints" / "last.ckpt"
    state = ckpt.load_state(last)
    assert state["seconds"] > 0
    state["seconds"] = 1000.0  # as if the first invocation had trained that long
    ckpt.save_state(last, state)
    clock = _Clock()
    monkeypatch.setattr(trainer, "time", clock)  # the resumed invocation's own seconds
    train_run(data, tmp_path / "b", cfg, progress=False)
    a, b = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    assert len(a) == 1 and float(a[0]["loss"]) > 0
    assert a == b
    # time_s counts the earlier invocation's seconds too
    rows = list(csv.DictReader((tmp_path / "b" / "history.csv").open()))
    assert 1000.0 < float(rows[-1]["time_s"]) <= 1000.0 + clock.t
