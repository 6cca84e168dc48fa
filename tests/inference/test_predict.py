"""``satpose predict``: the Kelvins 2019 CSV, the JSON with boxes and timings, and the
camera scaled to the image size."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.data.example import write_example_dataset  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_config):
    from satpose.training.api import train

    base = tmp_path_factory.mktemp("pred")
    data = write_example_dataset(base / "ds", layout="speed", n_train=6, n_test=2, size=(128, 80))
    run = base / "run"
    train(data, run, tiny_config(**{"optim.epochs": 1}), progress=False)
    return data, run


def test_predict_cli_writes_kelvins_csv_and_json(trained, tmp_path):
    from satpose.cli import app

    data, run = trained
    out = tmp_path / "sub"
    app(
        ["predict", str(run), str(data / "images" / "test"), "--out", str(out)],
        standalone_mode=False,
    )
    names = sorted(p.name for p in (data / "images" / "test").iterdir())
    rows = list(csv.reader((tmp_path / "sub.csv").open()))
    assert [r[0] for r in rows] == names  # no header, one row per image
    assert all(len(r) == 8 for r in rows)
    q = np.array([[float(v) for v in r[1:5]] for r in rows])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    doc = json.loads((tmp_path / "sub.json").read_text())
    assert [p["filename"] for p in doc["predictions"]] == names
    for p, r in zip(doc["predictions"], rows, strict=True):
        assert p["q"] == [float(v) for v in r[1:5]] and p["r"] == [float(v) for v in r[5:8]]
        assert len(p["box"]) == 4 and p["timings_ms"]["pose_ms"] > 0
        # the quick preset's two heads: the fused pose, or the transformer's where PnP failed
        assert p["method"] in ("fused", "transformer")
        assert len(p["keypoints"]) == 11 and len(p["keypoint_confidence"]) == 11
        assert (p["reprojection_px"] is None) == (p["method"] == "transformer")
        assert (p["box_pose"] is None) == (p["method"] == "transformer")
    assert doc["camera"]["width"] == 128
    from satpose.spacecraft import builtin

    tango = builtin("tango")
    assert doc["spacecraft"] == {"name": "tango", "keypoints": 11, "identity": tango.identity}
    from satpose.data.submission import read_submission

    sub = read_submission(tmp_path / "sub.csv", challenge="speed")
    assert [s.filename for s in sub] == names


def test_predictor_scales_camera_to_image(trained):
    import cv2

    from satpose.geometry import Camera
    from satpose.inference.predict import Predictor

    data, run = trained
    pred = Predictor.from_run(run, camera=Camera.speed())
    img = cv2.imread(str(next((data / "images" / "test").iterdir())), cv2.IMREAD_GRAYSCALE)
    (a,) = pred.predict([img])
    (b,) = pred.predict([cv2.resize(img, (256, 160), interpolation=cv2.INTER_LINEAR)])
    assert a.q.shape == (4,) and a.r.shape == (3,) and a.box.shape == (4,)
    assert np.all(a.box[2:] <= 128 + 1) and np.all(b.box[2:] <= 256 + 1)
    with pytest.raises(SatposeError, match="grayscale"):
        pred.predict([np.zeros((10, 10, 3), np.uint8)])


def test_predict_bad_inputs(trained, tmp_path):
    from satpose.data.images import list_images
    from satpose.inference.predict import Predictor

    _, run = trained
    with pytest.raises(SatposeError, match="no such file"):
        list_images([tmp_path / "missing.png"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SatposeError, match="holds no images"):
        list_images([tmp_path / "empty"])
    with pytest.raises(SatposeError, match="no such run folder or shipped model"):
        Predictor.from_run(tmp_path / "norun")


def test_tta_option_reaches_the_pipeline(trained, tmp_path):
    """``--tta/--no-tta`` (``Predictor.load(tta=...)``) overrides the run's settings,
    and the augmented pipeline gives other keypoint heatmaps (the turned crops')."""
    import cv2

    from satpose.cli import app
    from satpose.inference.predict import Predictor

    data, run = trained
    on, off = Predictor.load(run, tta=True), Predictor.load(run, tta=False)
    assert on.pipeline.settings.detector_flips and on.pipeline.settings.pose_turns == 4
    assert not off.pipeline.settings.detector_flips and off.pipeline.settings.pose_turns == 1
    img = cv2.imread(str(next((data / "images" / "test").iterdir())), cv2.IMREAD_GRAYSCALE)
    (a,), (b,) = on.predict([img]), off.predict([img])
    assert np.abs(a.keypoint_confidence - b.keypoint_confidence).max() > 1e-3
    for flag in ("--tta", "--no-tta"):
        out = tmp_path / flag.strip("-")
        app(["predict", str(run), str(data / "images" / "test"), "--out", str(out), flag],
            standalone_mode=False)  # fmt: skip
        assert len((tmp_path / f"{flag.strip('-')}.csv").read_text().splitlines()) == 2


def test_predictions_record_the_spacecraft_they_are_of(tmp_path):
    from satpose.geometry import Camera
    from satpose.inference.predict import Prediction, write_predictions
    from satpose.spacecraft import Spacecraft

    kp = np.random.default_rng(0).normal(size=(12, 3))
    sc = Spacecraft("pinwheel", kp, np.zeros(3), 1.5, 3.0, mesh="pinwheel.glb")
    p = Prediction(np.array([1.0, 0, 0, 0]), np.array([0, 0, 10.0]), np.zeros(4), filename="a")
    cam = Camera(100.0, 100.0, 64.0, 40.0, 128, 80)
    write_predictions(tmp_path / "p", [p], cam, spacecraft=sc)
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["spacecraft"] == {"name": "pinwheel", "keypoints": 12, "identity": sc.identity}
    write_predictions(tmp_path / "q", [p], cam)  # no record given: none written
    assert "spacecraft" not in json.loads((tmp_path / "q.json").read_text())


def test_predict_with_a_speedplus_domain_writes_the_2021_layout(trained, tmp_path):
    from satpose.cli import app
    from satpose.data.submission import read_submission

    data, run = trained
    images = str(data / "images" / "test")
    for domain in ("lightbox", "sunlamp"):
        args = ["predict", str(run), images, "--out", str(tmp_path / domain), "--domain", domain]
        app(args, standalone_mode=False)
    rows = list(csv.reader((tmp_path / "lightbox.csv").open()))
    assert rows and all(len(r) == 9 and r[0] == "lightbox" for r in rows)
    joined = tmp_path / "submission.csv"
    joined.write_text(
        (tmp_path / "lightbox.csv").read_text() + (tmp_path / "sunlamp.csv").read_text()
    )
    sub = read_submission(joined, challenge="speedplus")
    assert [s.domain for s in sub] == ["lightbox"] * len(rows) + ["sunlamp"] * len(rows)
    from typer.testing import CliRunner

    bad = ["predict", str(run), images, "--out", str(tmp_path / "x"), "--domain", "moon"]
    res = CliRunner().invoke(app, bad)
    assert res.exit_code == 2 and "'moon' is not one of" in res.output
    assert not (tmp_path / "x.csv").exists()


def test_write_predictions_refuses_an_unknown_domain(tmp_path):
    from satpose.geometry import Camera
    from satpose.inference.predict import Prediction, write_predictions

    p = Prediction(np.array([1.0, 0, 0, 0]), np.array([0, 0, 10.0]), np.zeros(4), filename="a")
    cam = Camera(100.0, 100.0, 64.0, 40.0, 128, 80)
    with pytest.raises(SatposeError, match="'moon'.*lightbox, sunlamp"):
        write_predictions(tmp_path / "p", [p], cam, domain="moon")
    assert not (tmp_path / "p.csv").exists()
