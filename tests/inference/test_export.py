"""ONNX export: ONNX Runtime gives the PyTorch poses, and the export runs without torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from satpose.errors import SatposeError
from satpose.geometry import Camera
from satpose.inference import onnx_predict as OP
from satpose.inference.predict import Predictor, camera_to_dict

TINY = {
    "model.pose.backbone": "tinynet_e",
    "model.pose.input_size": [64, 64],
    "model.pose.d_model": 16,
    "model.pose.dim_feedforward": 32,
    "model.pose.head_hidden": 32,
    "model.detector.input_size": [48, 80],
    "model.detector.channels": 8,
}
CAM = Camera.speed().scaled(240, 150)


def make_untrained_run(folder: Path, seed: int = 0) -> Path:
    """A run folder with randomly initialised tiny networks (weights need not be trained
    for PyTorch and ONNX Runtime to have to agree)."""
    from satpose.config import apply_overrides, load_preset
    from satpose.data.preprocess import HistogramMatcher
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import save_weights

    cfg = apply_overrides(load_preset("quick"), TINY)
    torch.manual_seed(seed)
    det = create_detector(cfg.model.detector)
    pose = create_pose_net(cfg.model.pose)
    torch.nn.init.normal_(det.score.weight, std=0.5)  # a box that depends on the image
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(cfg.to_yaml())
    save_weights(folder / "detector.safetensors", det.state_dict(), kind="detector")
    save_weights(folder / "pose.safetensors", pose.state_dict(), kind="pose")
    (folder / "dataset.json").write_text(json.dumps({"camera": camera_to_dict(CAM)}))
    hist = HistogramMatcher.from_images([np.arange(256, dtype=np.uint8).reshape(16, 16)])
    (folder / "train_histogram.json").write_text(json.dumps(hist.to_dict()))
    return folder


def make_images(n: int = 4, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        h, w = (150, 240) if k % 2 == 0 else (120, 192)  # two sizes: the camera is scaled
        img = rng.integers(0, 25, (h, w)).astype(np.uint8)
        x, y = rng.integers(10, w - 70), rng.integers(10, h - 50)
        cv2.rectangle(img, (int(x), int(y)), (int(x) + 50, int(y) + 30), 200, -1)
        out.append(img)
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from satpose.inference.export import export_run

    root = tmp_path_factory.mktemp("export")
    run = make_untrained_run(root / "run")
    res = export_run(run, root / "onnx")
    return run, root / "onnx", res


def test_onnx_runtime_gives_the_pytorch_poses(exported):
    run, onnx_dir, res = exported
    assert res.max_abs_diff is not None and res.max_abs_diff < 1e-4
    assert {p.name for p in res.files} >= {"detector.onnx", "pose.onnx", OP.EXPORT_FILE}
    assert not list(onnx_dir.glob("*.data"))  # weights inside the files
    imgs = make_images()
    ref = Predictor.from_run(run).predict(imgs)
    got = OP.OnnxPredictor.load(onnx_dir, threads=1).predict(imgs)
    q_ref, q_got = np.stack([p.q for p in ref]), np.stack([p.q for p in got])
    r_ref, r_got = np.stack([p.r for p in ref]), np.stack([p.r for p in got])
    assert np.all(np.isfinite(q_ref)) and np.all(np.isfinite(r_ref))
    assert np.abs(q_got - q_ref).max() <= 1e-4
    assert np.abs(r_got - r_ref).max() <= 1e-4
    np.testing.assert_allclose(np.stack([p.box for p in got]), np.stack([p.box for p in ref]),
                               atol=1e-3)  # fmt: skip
    # the detector sees the images: boxes differ between images
    assert np.ptp(np.stack([p.box for p in got])[:, 0]) > 1.0


def test_detector_helpers_match_the_torch_module():
    from satpose.model import detector as D

    rng = np.random.default_rng(0)
    img = rng.random((150, 240)).astype(np.float32)
    np.testing.assert_array_equal(OP.detector_input(img, (48, 80)), D.detector_input(img, (48, 80)))
    b = rng.random((5, 4))
    np.testing.assert_array_equal(
        OP.boxes_from_normalized(b, 240, 150), D.boxes_from_normalized(b, 240, 150)
    )


_NO_TORCH = """
import sys
# what the `onnx` extra does not install cannot be imported here
for name in ("torch", "torchvision", "timm", "kornia", "skimage", "matplotlib", "onnxscript"):
    sys.modules[name] = None
from satpose.cli import main
sys.argv = ["satpose", "predict", sys.argv[1], *sys.argv[3:], "--out", sys.argv[2],
            "--hist-match"]
try:
    main()
except SystemExit as e:
    assert e.code in (0, None), e.code
print("NO_TORCH_OK")
"""


def test_predict_on_an_export_runs_without_torch(exported, tmp_path):
    _, onnx_dir, _ = exported
    paths = []
    for k, img in enumerate(make_images(3)):
        paths.append(tmp_path / f"img{k}.png")
        cv2.imwrite(str(paths[-1]), img)
    out = tmp_path / "pred"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run(
        [sys.executable, "-c", _NO_TORCH, str(onnx_dir), str(out), *map(str, paths)],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert "NO_TORCH_OK" in res.stdout, res.stderr[-3000:]
    rows = (out.with_suffix(".csv")).read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows] == [p.name for p in paths]
    doc = json.loads(out.with_suffix(".json").read_text())
    ort = OP.OnnxPredictor.load(onnx_dir)
    ort.matcher = ort.train_matcher()
    direct = ort.predict([cv2.imread(str(paths[0]), 0)])[0]
    # batch of 3 in the CLI vs batch of 1 here: the same up to float32 reassociation
    np.testing.assert_allclose(doc["predictions"][0]["r"], direct.r, atol=1e-4)


def test_hist_match_uses_the_exported_histogram(exported):
    _, onnx_dir, _ = exported
    p = OP.OnnxPredictor.load(onnx_dir)
    m = p.train_matcher()
    img = make_images(1)[0]
    assert m(img).shape == img.shape


def test_a_bad_export_folder_is_a_one_line_error(tmp_path):
    with pytest.raises(SatposeError, match="satpose_export.json: cannot read"):
        OP.ExportInfo.read(tmp_path)
    (tmp_path / OP.EXPORT_FILE).write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(SatposeError, match="not a satpose ONNX export"):
        OP.ExportInfo.read(tmp_path)
    assert not OP.is_export(tmp_path / "nowhere")
