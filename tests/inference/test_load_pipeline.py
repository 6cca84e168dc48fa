"""One load path: a shipped model's name, a run folder and an ONNX export folder are each
resolved once by ``load_pipeline``, and predict / evaluate / report / export take all
three; an export evaluates to the run's per-image errors."""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("onnxruntime")

from satpose import zoo  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402

SPLIT = "synthetic/validation"


@pytest.fixture(scope="module")
def models(tmp_path_factory, tiny_config):
    """``(dataset, run, export, zoo folder)``: a one-epoch tiny run with the transformer
    head alone (its pose is deterministic in the networks' outputs, unlike RANSAC PnP on
    an untrained network's keypoints), its ONNX export and a zoo holding it as
    ``tango-tiny``."""
    from satpose.data.example import write_example_dataset
    from satpose.inference.export import export_run
    from satpose.training.api import train
    from satpose.zoo.ship import ship

    base = tmp_path_factory.mktemp("load")
    data = write_example_dataset(
        base / "ds", layout="speedplus", n_train=4, n_test=3, size=(128, 80)
    )
    run = base / "run"
    cfg = tiny_config(**{"optim.epochs": 1, "model.pose.heads": ["transformer"]})
    train(data, run, cfg, progress=False)
    export_run(run, base / "onnx", exporter="torchscript", check=False)
    ship(run, "tango-tiny", {"summary": "a test model"}, dest=base / "zoo" / "tango-tiny")
    return data, run, base / "onnx", base / "zoo"


@pytest.fixture
def calls(models, monkeypatch) -> list:
    """Every name resolution (``satpose.zoo.resolve_run``), with the test zoo installed."""
    monkeypatch.setattr(zoo, "ZOO_DIR", models[3])
    seen: list = []
    real = zoo.resolve_run

    def counted(run):
        seen.append(run)
        return real(run)

    monkeypatch.setattr(zoo, "resolve_run", counted)
    return seen


def _kinds(models) -> dict[str, str]:
    _, run, onnx, _ = models
    return {"shipped": "tango-tiny", "run": str(run), "export": str(onnx)}


def test_each_kind_resolves_once_for_predict_and_evaluate(models, calls, tmp_path):
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.inference.load import load_pipeline
    from satpose.inference.predict import predict_files

    data = models[0]
    images = sorted((data / "synthetic" / "images").iterdir())[:2]
    for kind, model in _kinds(models).items():
        calls.clear()
        loaded = load_pipeline(model, hist_match=True)
        assert (loaded.source.kind, len(calls)) == (kind, 1)
        assert loaded.matcher is not None and loaded.camera.size == (128, 80)
        assert (loaded.config is None) == (kind == "export")
        assert loaded.pipeline.backend.name == ("onnxruntime" if kind == "export" else "torch")
        calls.clear()
        res = predict_files(model, images, tmp_path / kind, hist_match=True, progress=False)
        assert len(res.predictions) == 2 and len(calls) == 1, (kind, calls)
        calls.clear()
        ev = evaluate_run(model, data, split=SPLIT, hist_match=True, progress=False, write=False)
        assert ev.summary["n"] == 3 and len(calls) == 1, (kind, calls)


def test_evaluate_on_an_export_gives_the_run_s_errors(models, tmp_path, capsys):
    from satpose.cli import app
    from satpose.metrics import read_per_image_csv

    data, run, onnx, _ = models
    tables = {}
    for name, model in (("run", run), ("export", onnx)):
        out = tmp_path / name
        app(["evaluate", str(model), str(data), "--split", SPLIT, "--out", str(out)],
            standalone_mode=False)  # fmt: skip
        rows = read_per_image_csv(out / "per_image.csv")
        text = capsys.readouterr().out
        (ours,) = [line for line in text.splitlines() if line.startswith("satpose ")]
        tables[name] = (rows, [float(v) for v in re.findall(r"-?\d+\.\d+", ours)])
    (rows_run, t2_run), (rows_onnx, t2_onnx) = tables["run"], tables["export"]
    assert [r["filename"] for r in rows_run] == [r["filename"] for r in rows_onnx]
    for key in ("e_rot_deg", "e_t_m", "iou", "e_t_rel", "score_speed"):
        a = np.array([r[key] for r in rows_run])
        b = np.array([r[key] for r in rows_onnx])
        assert np.isfinite(a).all(), key
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-4, err_msg=key)
    # the same Table II row, up to the rounding of its last printed digit
    assert len(t2_run) == 6
    np.testing.assert_allclose(t2_onnx, t2_run, rtol=1e-4, atol=1.5e-4)
    # the export's own results folder, and a report of it
    from satpose.report.report import build_report

    app(["evaluate", str(onnx), str(data), "--split", SPLIT], standalone_mode=False)
    assert (onnx / "eval" / "synthetic_validation" / "metrics.json").is_file()
    files = build_report(onnx, out=tmp_path / "rep")
    assert files.html.is_file() and files.metrics["split"] == SPLIT


def test_shipped_model_reports_from_its_results_beside_the_working_directory(
    models, calls, tmp_path, monkeypatch
):
    from satpose.cli import app

    data = models[0]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SatposeError, match=r"satpose evaluate tango-tiny "):
        app(["report", "tango-tiny"], standalone_mode=False)
    app(["evaluate", "tango-tiny", str(data), "--split", SPLIT], standalone_mode=False)
    app(["report", "tango-tiny"], standalone_mode=False)
    assert (tmp_path / "tango-tiny-report" / "report.html").is_file()
    assert not (models[3] / "tango-tiny" / "report").exists()  # nothing in the model


def _main(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    from satpose.cli import main

    monkeypatch.setattr(sys, "argv", ["satpose", *args])
    monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    with pytest.raises(SystemExit) as e:
        main()
    return int(e.value.code), capsys.readouterr().err


def test_a_path_that_is_none_of_the_three_is_a_one_line_error(
    models, tmp_path, monkeypatch, capsys
):
    from satpose.inference.load import load_pipeline, resolve_model

    data, run, onnx, _ = models
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "notes.txt").write_text("not a model\n")
    for path in (odd, odd / "notes.txt"):
        with pytest.raises(SatposeError) as err:
            load_pipeline(path)
        msg = str(err.value)
        assert msg.startswith(f"{path}: not a run folder") and "\n" not in msg
        assert "satpose_export.json" in msg and "shipped model" in msg
    assert resolve_model(odd, results=True).kind == "run"  # a report's results folder
    code, err = _main(monkeypatch, capsys, "evaluate", str(odd), str(data))
    assert code == 2 and err.strip() == f"error: {odd}: {msg.split(': ', 1)[1]}"
    # export of an export: one line, before anything is written
    code, err = _main(monkeypatch, capsys, "export", str(onnx), "--onnx", str(tmp_path / "o2"))
    assert code == 2 and "already an ONNX export" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()
    # a run folder's loader refuses an export by name
    from satpose.inference.torch_backend import load_run

    with pytest.raises(SatposeError, match="an ONNX export folder, not a run folder"):
        load_run(onnx)


def test_export_takes_a_shipped_model_by_name(models, calls, tmp_path):
    from satpose.cli import app

    app(["export", "tango-tiny", "--onnx", str(tmp_path / "o"), "--exporter", "torchscript",
         "--no-check"], standalone_mode=False)  # fmt: skip
    meta = json.loads((tmp_path / "o" / "satpose_export.json").read_text())
    assert meta["run"] == "tango-tiny"
    assert Path(tmp_path / "o" / "pose.onnx").is_file()
    shutil.rmtree(tmp_path / "o")
