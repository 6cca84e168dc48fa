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


def test_history_of_a_resumed_epoch_is_the_uninterrupted_one(tmp_path, tiny_config):
    from satpose.training.trainer import train_run

    data = write_example_dataset(
        tmp_path / "ds", layout="speedplus", n_train=6, n_test=2, size=(128, 80)
    )
    cfg = tiny_config(**{"optim.epochs": 1})  # one epoch of 3 batches
    train_run(data, tmp_path / "a", cfg, progress=False)
    part = apply_overrides(cfg, {"runtime.max_steps": 2})
    assert train_run(data, tmp_path / "b", part, progress=False).stopped_by == "max_steps"
    train_run(data, tmp_path / "b", cfg, progress=False)
    a, b = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    assert len(a) == 1 and float(a[0]["loss"]) > 0
    assert a == b
