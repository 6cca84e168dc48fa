"""The detector is kept by its own validation measure (mean IoU), the pose network by
the SPEED score."""

from __future__ import annotations

import csv
import math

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


# (the start's mean, then each epoch's), per-image spread, fine_tune_p, what is kept
FINE_TUNE_CASES = {
    "the start is best": ([0.1, 0.5, 0.3], [0.9, 0.2, 0.3], 0.0, 0.05, "start"),
    "an epoch gains on every image": ([0.9, 0.5, 0.3], [0.1, 0.2, 0.3], 0.0, 0.05, "epoch 2"),
    "the gain is within noise": ([0.9, 0.5, 0.8], [0.1, 0.2, 0.15], 1.0, 0.05, "start"),
    "any gain, as asked": ([0.9, 0.5, 0.8], [0.1, 0.2, 0.15], 1.0, 1.0, "epoch 1"),
}


@pytest.mark.parametrize("case", FINE_TUNE_CASES)
def test_a_fine_tune_keeps_its_starting_weights_unless_an_epoch_beats_them(
    tmp_path, tiny_config, tiny_run, monkeypatch, case
):
    import torch

    from satpose.model.weights import load_weights
    from satpose.training import sources
    from satpose.training.api import train

    data, start = tiny_run
    scores, ious, spread, p_max, kept = FINE_TUNE_CASES[case]
    scores, ious = list(scores), list(ious)
    real = sources.evaluate_labels
    done = [0]

    def scripted(*args, **kwargs):
        # validation scripted: each validation's means, per-image values about them
        # (zero-mean offsets, turned by one image at every validation: with a spread,
        # the per-image gains on the start are noisy), the rest as measured
        summ, per = real(*args, **kwargs)
        offset = np.zeros(len(per))
        offset[:2] = (1.0, -1.0)
        offset = spread * np.roll(offset, done[0])
        done[0] += 1
        iou, score = ious.pop(0), scores.pop(0)
        per = [
            {**r, "iou": iou + o, "score_speed": score - o}
            for r, o in zip(per, offset, strict=True)
        ]
        t2 = {**summ["table2"], "mean_iou": iou}
        return {**summ, "speed_score": score, "table2": t2}, per

    monkeypatch.setattr(sources, "evaluate_labels", scripted)
    run = tmp_path / "ft"
    cfg = tiny_config(
        **{
            "optim.epochs": 2,
            "optim.lr": 3e-3,
            "weights": str(start),
            "runtime.fine_tune_p": p_max,
        }
    )
    res = train(data, run, cfg, progress=False)
    assert not scores and not ious  # validated before the first step and after each epoch
    rows = list(csv.DictReader((run / "history.csv").open()))
    assert [(int(r["epoch"]), int(r["step"]) == 0) for r in rows] == [
        (-1, True),
        (0, False),
        (1, False),
    ]
    assert math.isnan(float(rows[0]["loss"]))  # no training yet
    assert res.best_label == ("the starting weights" if kept == "start" else kept)
    # the start's per-image values are in the checkpoint: a resumed run judges the same
    from satpose.training import checkpoint as ckpt

    saved = ckpt.load_state(run / "checkpoints" / "last.ckpt")["start_values"]
    start_iou = FINE_TUNE_CASES[case][1][0]
    assert saved["iou"] == pytest.approx([start_iou + spread, start_iou - spread, start_iou])
    for kind in ("pose", "detector"):
        a, _ = load_weights(start / f"{kind}.safetensors", kind=kind)
        b, _ = load_weights(run / f"{kind}.safetensors", kind=kind)
        assert all(torch.equal(a[k], b[k]) for k in a) == (kept == "start"), kind
