"""Shipped models: found by name wherever a run folder is taken, listed by
``satpose models``, and a fine-tune (``--weights``) starts from their networks."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from satpose import zoo
from satpose.errors import SatposeError


@pytest.fixture
def fake_zoo(tmp_path, monkeypatch) -> Path:
    """An empty shipped-model folder in place of the package's."""
    d = tmp_path / "zoo"
    d.mkdir()
    monkeypatch.setattr(zoo, "ZOO_DIR", d)
    return d


def test_names_resolve_and_paths_win(fake_zoo, tmp_path) -> None:
    with pytest.raises(SatposeError, match="no such run folder or shipped model"):
        zoo.resolve_run("tango-nothing")
    (fake_zoo / "half").mkdir()  # a folder without networks is not a model
    assert zoo.shipped_models() == []
    local = tmp_path / "tango-quick"
    local.mkdir()
    assert zoo.resolve_run(local) == local  # an existing path is taken as it is


@pytest.mark.slow
def test_shipped_model_predicts_lists_and_fine_tunes(
    fake_zoo, tmp_path, tiny_config, monkeypatch
) -> None:
    torch = pytest.importorskip("torch")
    from typer.testing import CliRunner

    from satpose.cli import app
    from satpose.config import apply_overrides
    from satpose.data.example import write_example_dataset
    from satpose.model.weights import load_weights
    from satpose.training.api import train

    data = write_example_dataset(tmp_path / "ds", layout="speed", n_train=6, n_test=2)
    cfg = tiny_config(**{"optim.epochs": 1})
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.zoo.ship import ship

    train(data, tmp_path / "run", cfg, progress=False)
    ev = evaluate_run(tmp_path / "run", data, split="train", progress=False)
    card = {"summary": "a test model", "data": "6 renders", "metrics": ev.summary}
    shipped = ship(tmp_path / "run", "tango-test", card)
    assert shipped == fake_zoo / "tango-test"
    written = json.loads((shipped / zoo.CARD).read_text())
    assert written["metrics"]["evaluated on"].startswith(f"{ev.summary['n']} images")
    assert "steps" in written["training"]
    assert json.loads((shipped / "dataset.json").read_text())["path"] == "ds"  # no machine path
    assert [m.name for m in zoo.shipped_models()] == ["tango-test"]
    assert zoo.resolve_run("tango-test") == shipped and zoo.is_shipped(shipped)

    # the detector of a run that trained it alone (another network), beside the first
    # run's pose network: its weights and its config section go together
    from satpose.config import load_config

    det_cfg = apply_overrides(cfg, {"optim.pose_every": 0, "model.detector.channels": 8})
    train(data, tmp_path / "det", det_cfg, progress=False)
    both = ship(tmp_path / "run", "tango-both", card, detector_from=tmp_path / "det")
    for kind, source in (("pose", "run"), ("detector", "det")):
        got = (both / f"{kind}.safetensors").read_bytes()
        assert got == (tmp_path / source / f"{kind}.safetensors").read_bytes(), kind
    shipped_cfg = load_config(both / "config.yaml")
    assert shipped_cfg.model.detector == det_cfg.model.detector
    assert shipped_cfg.model.pose == cfg.model.pose and shipped_cfg.optim == cfg.optim
    assert "steps" in json.loads((both / zoo.CARD).read_text())["detector training"]
    res = CliRunner().invoke(
        app, ["predict", str(both), str(data / "images" / "test"), "--out", str(tmp_path / "b")]
    )
    assert res.exit_code == 0, res.output
    shutil.rmtree(both)  # the listing below is of the first model alone

    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    res = runner.invoke(app, ["models"])
    assert res.exit_code == 0 and "tango-test: a test model" in res.output
    # the quick preset's test-time aids, in words
    aids = "test-time: detector inputs also mirrored; crops in 4 turns; more crops, in turn, at "
    assert aids + "1.1x, 2x the box where PnP finds no pose" in res.output
    res = runner.invoke(app, ["predict", "tango-test", str(data / "images" / "test"), "--out", "p"])
    assert res.exit_code == 0, res.output
    assert len((tmp_path / "p.csv").read_text().splitlines()) == 2
    res = runner.invoke(app, ["evaluate", "tango-test", str(data), "--split", "train", "--no-tta"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "tango-test-eval" / "train" / "metrics.json").is_file()
    assert not (shipped / "eval").exists()  # nothing written into the model's folder

    # a fine-tune at a vanishing learning rate keeps the shipped weights (BatchNorm statistics
    # aside): they were loaded, not drawn at random
    vanish = {"optim.lr": 1e-30, "optim.detector_lr": 1e-30}
    ft = apply_overrides(cfg, {"weights": "tango-test", **vanish})
    train(data, tmp_path / "ft", ft, progress=False)
    for kind in ("pose", "detector"):
        a, _ = load_weights(shipped / f"{kind}.safetensors", kind=kind)
        b, _ = load_weights(tmp_path / "ft" / f"{kind}.safetensors", kind=kind)
        conv = [k for k in a if k.endswith("weight") and a[k].ndim == 4]
        assert conv and all(torch.equal(a[k], b[k]) for k in conv)


def test_demo_fine_tunes_the_shipped_model_when_installed(fake_zoo) -> None:
    from satpose.workflows.demo import FULL, TINY, start_weights

    assert start_weights(FULL, from_scratch=False) is None  # none installed
    d = fake_zoo / "tango-quick"
    d.mkdir()
    for f in ("config.yaml", "detector.safetensors", "pose.safetensors", zoo.CARD):
        (d / f).write_text("{}")
    assert start_weights(FULL, from_scratch=False) == "tango-quick"
    assert start_weights(FULL, from_scratch=True) is None
    assert start_weights(TINY, from_scratch=False) is None  # the tests' tiny networks


def test_a_fine_tune_keeps_the_sizes_of_its_weights_unless_told_otherwise(tmp_path) -> None:
    from satpose.config import load_preset, resolve_config

    run = tmp_path / "run"
    run.mkdir()
    own = load_preset("quick").to_dict()
    own["model"]["pose"]["input_size"] = [96, 96]
    own["model"]["detector"]["refine_scale"] = 1.3
    own["model"]["detector"]["refine_passes"] = 1
    own["model"]["detector"]["input_size"] = [64, 96]
    (run / "config.yaml").write_text(json.dumps(own))  # YAML reads JSON
    kept = zoo.weights_sizes(run)
    assert kept == {
        "model.pose.input_size": [96, 96],
        "model.detector.input_size": [64, 96],
        "model.detector.refine_scale": 1.3,
        "model.detector.refine_passes": 1,
    }

    cfg = resolve_config("quick", None, {}, defaults=kept)  # the weights' sizes, not the preset's
    assert list(cfg.model.pose.input_size) == [96, 96] and cfg.model.detector.refine_scale == 1.3
    cfg = resolve_config("quick", None, {"model.pose.input_size": [64, 64]}, defaults=kept)
    assert list(cfg.model.pose.input_size) == [64, 64]  # --set wins
    assert cfg.model.detector.refine_scale == 1.3
    f = tmp_path / "mine.yaml"
    f.write_text("model:\n  detector:\n    refine_scale: 2.0\n")
    cfg = resolve_config("quick", f, {}, defaults=kept)
    assert cfg.model.detector.refine_scale == 2.0  # and so does a config file
    assert list(cfg.model.pose.input_size) == [96, 96]
    with pytest.raises(SatposeError, match="no such run folder"):
        zoo.weights_sizes(tmp_path / "nothing")

    # the demo's (and bench_accuracy's) fine-tune: the detector alone, at the weights' sizes
    from satpose.config import apply_overrides
    from satpose.workflows.demo import fine_tune_overrides

    cfg = apply_overrides(load_preset("quick"), fine_tune_overrides(str(run)))
    assert list(cfg.model.pose.input_size) == [96, 96] and cfg.model.detector.refine_scale == 1.3
    assert cfg.model.detector.refine_passes == 1 and list(cfg.model.detector.input_size) == [64, 96]
    assert cfg.optim.pose_every == 0 and cfg.weights == str(run)

    # an API fine-tune at other sizes is told, one line per size
    assert zoo.size_differences(run, cfg) == []
    notes = zoo.size_differences(run, load_preset("quick"))
    assert len(notes) == 4 and all("trained with" in n for n in notes)
    assert "model.pose.input_size = [96, 96], this run has [128, 128]" in notes[0]
    # a run that trains no detector (a crop dataset's) is not told of the detector's
    pose_only = zoo.size_differences(run, load_preset("quick"), detector=False)
    assert pose_only == [n for n in notes if "model.pose." in n] and len(pose_only) == 1
