"""A run on a dataset of another spacecraft than Tango: the pose network gets one
heatmap per keypoint of the dataset's ``spacecraft.json``, the run, its predictions
and its ONNX export carry the object, a fine-tune from a Tango run re-initialises the
keypoint head (and says so), and resume / evaluate with a dataset of another object
are one-line errors.

The other object is Tango with a twelfth keypoint (its body centre): the labels' poses
are what matter, the keypoint targets are the projections of the spacecraft's
keypoints."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.data.example import write_example_dataset  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402
from satpose.spacecraft import Spacecraft, builtin, read_spacecraft, write_spacecraft  # noqa: E402


def tango_plus_centre() -> Spacecraft:
    """Tango's 11 keypoints and its body centre: 12 keypoints."""
    t = builtin("tango")
    return Spacecraft(
        name="tango12",
        keypoints=np.vstack([t.keypoints, t.centre]),
        centre=t.centre,
        span=t.span,
        bounding_radius=t.bounding_radius,
        edges=t.edges,
        mesh=t.mesh,
    )


@pytest.fixture(scope="module")
def run12(tmp_path_factory, tiny_config):
    """``(dataset, run)``: a one-epoch tiny run on a 12-keypoint SPEED+ example set."""
    from satpose.training.api import train

    base = tmp_path_factory.mktemp("sc12")
    data = write_example_dataset(
        base / "ds", layout="speedplus", n_train=4, n_test=3, size=(128, 80)
    )
    write_spacecraft(data, tango_plus_centre())
    run = base / "run"
    train(data, run, tiny_config(**{"optim.epochs": 1}), progress=False)
    return data, run


def test_the_run_is_built_for_the_dataset_s_keypoints(run12, tmp_path) -> None:
    from satpose.cli import app
    from satpose.config import load_config
    from satpose.model.weights import load_weights

    data, run = run12
    sc = read_spacecraft(run)
    assert sc.name == "tango12" and sc.n_keypoints == 12
    assert sc.identity == tango_plus_centre().identity
    assert load_config(run / "config.yaml").model.pose.keypoints.n_keypoints == 12
    state, meta = load_weights(run / "pose.safetensors", kind="pose")
    assert state["keypoint_head.out.weight"].shape[0] == 12
    assert meta["keypoints"]["n_keypoints"] == 12
    out = tmp_path / "preds"
    images = data / "lightbox" / "images"
    app(["predict", str(run), str(images), "--out", str(out)], standalone_mode=False)
    preds = json.loads((tmp_path / "preds.json").read_text())["predictions"]
    assert len(preds) == 3
    for p in preds:
        assert len(p["keypoints"]) == 12 and len(p["keypoint_confidence"]) == 12


def test_a_fine_tune_from_a_tango_run_re_initialises_the_keypoint_head(
    run12, tiny_run, tiny_config, tmp_path, capsys
) -> None:
    from safetensors.torch import load_file

    from satpose.training.trainer import Trainer

    data12, _ = run12
    _, tango_run = tiny_run
    cfg = tiny_config(**{"optim.epochs": 1, "weights": str(tango_run)})
    trainer = Trainer(data12, tmp_path / "ft", cfg, progress=False)
    trainer.setup()
    trainer.writer.close()
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if "keypoint head re-initialised" in ln]
    assert len(lines) == 1 and lines[0].endswith("keypoint head re-initialised: 11 -> 12 keypoints")
    assert "keypoints" in trainer.nets.random_heads  # the start is not kept as a "best"
    start = load_file(str(tango_run / "pose.safetensors"))
    now = trainer.nets.pose.state_dict()
    changed = sorted(k for k in start if now[k].shape != start[k].shape)
    assert changed == ["keypoint_head.out.bias", "keypoint_head.out.weight"]
    for k, v in start.items():  # every other tensor comes from the Tango run
        if k not in changed:
            assert torch.equal(now[k], v), k
    assert now["keypoint_head.out.weight"].shape[0] == 12
    assert read_spacecraft(tmp_path / "ft").n_keypoints == 12
    # the same weights onto Tango data: nothing to re-initialise
    data11, _ = tiny_run
    again = Trainer(data11, tmp_path / "ft11", cfg, progress=False)
    again.setup()
    again.writer.close()
    assert "re-initialised" not in capsys.readouterr().out
    assert "keypoints" not in again.nets.random_heads


def test_resume_and_evaluate_with_another_object_are_one_line_errors(
    run12, tiny_run, tiny_config, monkeypatch, capsys
) -> None:
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.training.api import train

    data12, run = run12
    data11, tango_run = tiny_run
    before = (run / "history.csv").read_text()
    with pytest.raises(SatposeError) as e:
        train(data11, run, tiny_config(**{"optim.epochs": 1}), progress=False)
    msg = str(e.value)
    assert "\n" not in msg and str(data11) in msg and "'tango'" in msg and "tango12" in msg
    assert (run / "history.csv").read_text() == before  # the run is left as it was
    assert read_spacecraft(run).n_keypoints == 12
    with pytest.raises(SatposeError) as e:
        evaluate_run(run, data11, progress=False, write=False)
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{data11}: shows 'tango'")
    # the command line: exit code 2 and the one line
    from satpose.cli import main

    monkeypatch.setattr(sys, "argv", ["satpose", "evaluate", str(tango_run), str(data12)])
    monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    with pytest.raises(SystemExit) as ex:
        main()
    err = capsys.readouterr().err.strip()
    assert ex.value.code == 2 and len(err.splitlines()) == 1
    assert f"{data12}: shows 'tango12' (12 keypoints" in err


def test_the_export_carries_the_object_and_gives_its_keypoints(run12, tmp_path) -> None:
    pytest.importorskip("onnxruntime")
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.inference.export import export_run
    from satpose.inference.load import load_pipeline

    data, run = run12
    out = tmp_path / "onnx"
    export_run(run, out, exporter="torchscript", check=False)
    assert read_spacecraft(out) == read_spacecraft(run)
    meta = json.loads((out / "satpose_export.json").read_text())
    assert meta["spacecraft"]["keypoints"] == 12
    assert meta["spacecraft"]["identity"] == read_spacecraft(run).identity
    ds = Dataset.open(data)
    sp = ds.split("lightbox/test")
    imgs = [read_gray(sp.image_path(lb)) for lb in sp.labels]
    onnx = load_pipeline(out)
    assert onnx.source.kind == "export" and onnx.settings.spacecraft.n_keypoints == 12
    res = onnx.pipeline.infer(imgs, ds.camera)
    ref = load_pipeline(run).pipeline.infer(imgs, ds.camera)
    assert res["keypoints"].shape == (3, 12, 2)
    np.testing.assert_allclose(res["keypoints"], ref["keypoints"], atol=1e-2)
    # an export without the file (made before it existed) reads as Tango: 11 body
    # points for 12 heatmaps cannot be decoded, which is said in one line
    (out / "spacecraft.json").unlink()
    tango = load_pipeline(out)
    assert tango.settings.spacecraft.name == "tango"
    with pytest.raises(SatposeError, match="12 keypoint heatmaps, the spacecraft has 11"):
        tango.pipeline.infer(imgs, ds.camera)


def test_a_run_folder_without_the_file_is_tango(tiny_run, tmp_path) -> None:
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.inference.load import load_pipeline

    data, run = tiny_run
    assert read_spacecraft(run).identity == builtin("tango").identity
    old = tmp_path / "old_run"
    shutil.copytree(run, old, ignore=shutil.ignore_patterns("tb", "checkpoints"))
    (old / "spacecraft.json").unlink()  # a run made before the file existed
    ds = Dataset.open(data)
    sp = ds.split("lightbox/test")
    imgs = [read_gray(sp.image_path(lb)) for lb in sp.labels]
    a = load_pipeline(old)
    b = load_pipeline(run)
    assert a.settings.spacecraft == builtin("tango")
    ra, rb = a.pipeline.infer(imgs, ds.camera), b.pipeline.infer(imgs, ds.camera)
    np.testing.assert_array_equal(ra["q"], rb["q"])
    np.testing.assert_array_equal(ra["keypoints"], rb["keypoints"])
    # a spacecraft.json whose keypoint count is not the network's: one line
    write_spacecraft(old, tango_plus_centre())
    with pytest.raises(SatposeError, match="12 keypoints, but the run's pose network has 11"):
        load_pipeline(old)
