"""The edge detector through ``satpose export``: its ONNX graph gives the PyTorch
network's box and confidence, and the export records the flagging threshold."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from satpose.geometry import Camera  # noqa: E402

CAM = Camera.speed().scaled(320, 200)
EDGE = {
    "model.pose.heads": ["transformer"],
    "model.detector.name": "edge_detector",
    "model.detector.backbone": "mobilenetv3_small_050",
    "model.detector.levels": [1, 2, 3, 4],
    "model.detector.input_size": [64, 96],
    "model.detector.channels": 8,
    "model.detector.input_gamma": 0.5,
    "model.detector.mask_head": True,
    "model.detector.refine_passes": 1,
    "model.detector.min_confidence": 0.3,
}


def _untrained_run(folder, tiny: dict):
    import torch

    from satpose.config import apply_overrides, load_preset
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import save_weights

    cfg = apply_overrides(load_preset("quick"), {**tiny, **EDGE})
    torch.manual_seed(0)
    det, pose = create_detector(cfg.model.detector), create_pose_net(cfg.model.pose)
    torch.nn.init.normal_(det.head.weight, std=0.5)  # boxes that depend on the image
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(cfg.to_yaml())
    save_weights(folder / "detector.safetensors", det.eval().state_dict(), kind="detector")
    save_weights(folder / "pose.safetensors", pose.eval().state_dict(), kind="pose")
    (folder / "dataset.json").write_text(json.dumps({"camera": CAM.to_dict()}))
    return folder


def test_edge_detector_exports_with_its_confidence(tmp_path, tiny_overrides):
    from satpose.inference.export import export_run
    from satpose.inference.onnx_backend import EXPORT_FILE, session
    from satpose.inference.predict import Predictor

    run = _untrained_run(tmp_path / "run", tiny_overrides)
    res = export_run(run, tmp_path / "onnx", exporter="torchscript")
    assert res.max_abs_diff is not None and res.max_abs_diff < 1e-4
    meta = json.loads((tmp_path / "onnx" / EXPORT_FILE).read_text())
    assert meta["detector"]["min_confidence"] == 0.3
    assert "confidence" in meta["detector"]["output"]
    x = np.random.default_rng(0).random((2, 1, 64, 96), dtype=np.float32)
    (out,) = session(tmp_path / "onnx" / "detector.onnx", 1).run(None, {"image": x})
    assert out.shape == (2, 5) and np.all((out[:, 4] >= 0) & (out[:, 4] <= 1))
    rng = np.random.default_rng(1)
    imgs = [rng.integers(0, 255, (200, 320)).astype(np.uint8) for _ in range(3)]
    ref = Predictor.from_run(run).infer(imgs)
    got = Predictor.from_export(tmp_path / "onnx", threads=1).infer(imgs)
    np.testing.assert_allclose(got["confidence"], ref["confidence"], atol=1e-4)
    np.testing.assert_array_equal(got["flagged"], ref["flagged"])
    np.testing.assert_allclose(got["box_coarse"], ref["box_coarse"], atol=1e-2)
