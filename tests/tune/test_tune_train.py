"""Tuning with the real training objective: a 2-trial study of a tiny model on a tiny
dataset, driven through the ``satpose tune`` command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

pytest.importorskip("timm")


@pytest.mark.slow
def test_two_trial_study_with_training(tmp_path: Path, tiny_overrides) -> None:
    import optuna
    from typer.testing import CliRunner

    from satpose.cli import app
    from satpose.config import load_config
    from satpose.data.example import write_example_dataset

    data = write_example_dataset(
        tmp_path / "ds", layout="speedplus", n_train=4, n_test=2, size=(128, 80)
    )
    cfg = {
        "space": {
            "lr": {"key": "optim.lr", "type": "float", "low": 1e-4, "high": 1e-2, "log": True},
            "dropout": {"key": "model.pose.dropout", "type": "float", "low": 0.0, "high": 0.3},
            "depth": {"key": "model.pose.num_encoder_layers", "type": "int", "low": 1, "high": 2},
        },
        "objective": {
            "kind": "train",
            "preset": "quick",
            "overrides": {**tiny_overrides, "optim.epochs": 1},
        },
        "sampler": {"name": "random", "seed": 0},
        "study": {"trials": 2},
    }
    (tmp_path / "tune.yaml").write_text(yaml.safe_dump(cfg))
    out = tmp_path / "study"
    res = CliRunner().invoke(
        app,
        [
            "tune",
            str(tmp_path / "tune.yaml"),
            "--study",
            "t",
            "--data",
            str(data),
            "--out",
            str(out),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "trial 1:" in res.output and "best so far" in res.output
    study = optuna.load_study(study_name="t", storage=f"sqlite:///{out / 'study.db'}")
    trials = study.get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
    for t in trials:
        run = out / "trials" / f"{t.number:04d}"
        tc = load_config(run / "config.yaml")  # the trial's parameters reached training
        assert tc.optim.lr == pytest.approx(t.params["lr"])
        assert tc.model.pose.dropout == pytest.approx(t.params["dropout"])
        assert tc.model.pose.num_encoder_layers == t.params["depth"]
        assert t.value == pytest.approx(math.log(t.user_attrs["score"]))
    results = json.loads((out / "results.json").read_text())
    assert results["trials"] == {"complete": 2}
    best = min(trials, key=lambda t: t.value)
    assert results["best_observed"]["trial"] == best.number
