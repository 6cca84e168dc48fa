"""The detector is kept by its own validation measure (mean IoU), the pose network by
the SPEED score."""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")


def test_each_network_is_kept_at_its_own_best_validation(tmp_path, tiny_config):
    import torch

    from satpose.data.example import write_example_dataset
    from satpose.model.weights import load_weights
    from satpose.training import checkpoint as ckpt
    from satpose.training.api import train

    data = write_example_dataset(
        tmp_path / "ds", layout="speedplus", n_train=4, n_test=2, size=(128, 80)
    )
    run = tmp_path / "run"
    train(data, run, tiny_config(**{"optim.epochs": 3, "optim.lr": 3e-3}), progress=False)
    rows = list(csv.DictReader((run / "history.csv").open()))
    iou = np.array([float(r["val_mean_iou"]) for r in rows])
    score = np.array([float(r["val_speed_score"]) for r in rows])
    state = ckpt.load_state(run / "checkpoints" / "last.ckpt")
    assert state["best_iou"] == pytest.approx(iou.max())
    for kind, best in (("detector", int(np.argmax(iou))), ("pose", int(np.argmin(score)))):
        saved, _ = load_weights(run / f"{kind}.safetensors", kind=kind)
        final = state[kind]
        same = all(torch.equal(saved[k], final[k]) for k in saved)
        assert same == (best == len(rows) - 1), (kind, iou, score)
