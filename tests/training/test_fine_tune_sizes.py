"""A fine-tune through the Python API at other sizes than its weights' is told so."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")


def test_an_api_fine_tune_at_another_refinement_is_told(tmp_path, tiny_config, tiny_run, capsys):
    from satpose.training.api import train

    data, start = tiny_run
    passes = tiny_config().model.detector.refine_passes
    extra = {"optim.epochs": 1, "runtime.max_steps": 1, "weights": str(start)}
    train(data, tmp_path / "same", tiny_config(**extra), progress=False)
    assert "trained with" not in capsys.readouterr().out
    other = {**extra, "model.detector.refine_passes": passes + 1}
    train(data, tmp_path / "other", tiny_config(**other), progress=False)
    out = capsys.readouterr().out
    assert f"model.detector.refine_passes = {passes}, this run has {passes + 1}" in out
