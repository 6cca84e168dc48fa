"""ONNX export: the live pipeline on ONNX Runtime gives the PyTorch boxes and poses end
to end, and an export runs without torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")
pytest.importorskip("onnxruntime")

from satpose.data.preprocess import to_float  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402
from satpose.geometry import Camera, detector_input  # noqa: E402
from satpose.inference import onnx_backend as OB  # noqa: E402
from satpose.inference.predict import Predictor, train_matcher  # noqa: E402

#: Tiny networks with the quick preset's detector input (80 x 128) and its refinement
#: pass: a 960 x 600 image goes into the detector at a non-integer ratio (7.5).
TINY = {
    "model.pose.heads": ["transformer"],
    "model.pose.backbone": "tinynet_e",
    "model.pose.input_size": [48, 48],
    "model.pose.d_model": 16,
    "model.pose.dim_feedforward": 32,
    "model.pose.head_hidden": 32,
    # the box_detector on tinynet_e, whose sensitivity the tolerances below were set
    # for (the edge detector's export: tests/model/test_detector_export.py)
    "model.detector.name": "box_detector",
    "model.detector.backbone": "tinynet_e",
    "model.detector.levels": [2, 3],
    "model.detector.input_gamma": 1.0,
    "model.detector.mask_head": False,
    "model.detector.input_size": [80, 128],
    "model.detector.channels": 8,
    "model.detector.refine_passes": 1,
}
SIZE = (960, 600)
CAM = Camera.speed().scaled(*SIZE)


def _calibrate_batchnorm(net, x: np.ndarray) -> None:
    """BatchNorm statistics of a batch ``(B, h, w)``, so that an untrained network's
    outputs vary with its input as a trained one's do."""
    import torch

    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.momentum = 1.0
    net.train()
    with torch.no_grad():
        net(torch.from_numpy(x[:, None].astype(np.float32)))
    for m in net.modules():  # no near-constant channel blown up (an untrained net's
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):  # gain stays about 1)
            m.running_var.clamp_(min=0.1)
    net.eval()


def make_untrained_run(folder: Path, seed: int = 0, **overrides) -> Path:
    """A run folder with randomly initialised tiny networks (weights need not be trained
    for PyTorch and ONNX Runtime to have to agree)."""
    import torch

    from satpose.config import apply_overrides, load_preset
    from satpose.data.preprocess import HistogramMatcher
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import save_weights

    cfg = apply_overrides(load_preset("quick"), {**TINY, **overrides})
    torch.manual_seed(seed)
    det = create_detector(cfg.model.detector)
    pose = create_pose_net(cfg.model.pose)
    torch.nn.init.normal_(det.score.weight, std=2.0)  # a box that depends on the image
    imgs = [to_float(im) for im in make_images(8, seed=seed + 100)]
    for net, size in ((det, cfg.model.detector.input_size), (pose, cfg.model.pose.input_size)):
        _calibrate_batchnorm(net, np.stack([detector_input(im, size) for im in imgs]))
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(cfg.to_yaml())
    save_weights(folder / "detector.safetensors", det.state_dict(), kind="detector")
    save_weights(folder / "pose.safetensors", pose.state_dict(), kind="pose")
    (folder / "dataset.json").write_text(json.dumps({"camera": CAM.to_dict()}))
    hist = HistogramMatcher.from_images([np.arange(256, dtype=np.uint8).reshape(16, 16)])
    (folder / "train_histogram.json").write_text(json.dumps(hist.to_dict()))
    return folder


def make_images(n: int, seed: int = 1, size: tuple[int, int] = SIZE) -> list[np.ndarray]:
    """Dark noisy images with a textured bright polygon of random size and place."""
    rng = np.random.default_rng(seed)
    w, h = size
    out = []
    for _ in range(n):
        img = rng.integers(0, 25, (h, w)).astype(np.uint8)
        r = rng.uniform(0.04, 0.3) * w
        c = rng.uniform([r, r * 0.7], [w - r, h - r * 0.7])
        ang = np.sort(rng.uniform(0, 2 * np.pi, 7))
        pts = c + r * rng.uniform(0.5, 1.0, (7, 1)) * np.stack([np.cos(ang), np.sin(ang)], 1)
        cv2.fillPoly(img, [np.rint(pts).astype(np.int32)], int(rng.integers(120, 230)))
        img = cv2.GaussianBlur(img, (0, 0), 1.0)
        out.append(np.clip(img + rng.integers(0, 30, (h, w)), 0, 255).astype(np.uint8))
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from satpose.inference.export import export_run

    root = tmp_path_factory.mktemp("export")
    run = make_untrained_run(root / "run")
    # TorchScript exporter: the same graphs, about 4x faster to export than dynamo
    res = export_run(run, root / "onnx", exporter="torchscript")
    return run, root / "onnx", res


def test_export_files_and_network_check(exported):
    _, onnx_dir, res = exported
    assert res.max_abs_diff is not None and res.max_abs_diff < 1e-4
    assert {p.name for p in res.files} >= {"detector.onnx", "pose.onnx", OB.EXPORT_FILE}
    assert not list(onnx_dir.glob("*.data"))  # weights inside the files
    info = OB.ExportInfo.read(onnx_dir)
    assert info.settings.detector_input == (80, 128) and info.settings.refine_passes == 1
    assert info.camera == CAM


#: End-to-end tolerances, torch vs ONNX Runtime: boxes (px), q, r (m: absolute,
#: relative). The networks differ by about 1e-6 and the pipeline only carries that
#: over (measured here: at most 6e-4 px, 1e-5, 3e-5 m). The former pipeline, whose
#: crops chose an integer pre-averaging factor and grid from the window, failed both
#: tests below (q 1.4e-4 and r 3.4e-4 m on the 16 images; 5.7e-2 px, 3e-3 and 4.9e-3 m
#: where a window edge falls between the backends).
BOX_TOL, Q_TOL, R_TOL = 5e-3, 5e-5, (1e-4, 1e-5)


def assert_agree(got: dict, ref: dict) -> None:
    for key in ("box_coarse", "box"):
        np.testing.assert_allclose(got[key], ref[key], atol=BOX_TOL, rtol=0, err_msg=key)
    sign = np.sign(np.sum(got["q"] * ref["q"], axis=1, keepdims=True))
    np.testing.assert_allclose(got["q"] * sign, ref["q"], atol=Q_TOL, rtol=0, err_msg="q")
    np.testing.assert_allclose(got["r"], ref["r"], atol=R_TOL[0], rtol=R_TOL[1], err_msg="r")


def test_backends_agree_end_to_end(exported):
    """The whole pipeline (resize, coarse box, refinement window, crop, decode) on
    PyTorch and on ONNX Runtime, 960x600 images into the 128x80 detector input."""
    run, onnx_dir, _ = exported
    imgs = make_images(16)
    ref = Predictor.from_run(run).infer(imgs)
    got = Predictor.from_export(onnx_dir, threads=1).infer(imgs)
    assert np.all(np.isfinite(ref["q"])) and np.all(np.isfinite(ref["r"]))
    assert np.ptp(ref["box"][:, 0]) > 10.0  # the detector sees the images
    assert np.any(np.abs(ref["box"] - ref["box_coarse"]) > 0.5)  # the refinement pass works
    assert_agree(got, ref)


def _scale_between(box_t: np.ndarray, box_o: np.ndarray, aspect: float, min_w: float) -> float:
    """A window scale (:func:`satpose.geometry.crop_window`) that puts the left edge of
    the window about ``box_t`` and the one about ``box_o`` on the two sides of an
    integer: x0 = cx + 0.5 - w / 2 with w = scale * max(bw, bh * aspect)."""

    def cx_w(b):
        return 0.5 * (b[0] + b[2]), max(b[2] - b[0], (b[3] - b[1]) * aspect)

    (ct, wt), (co, wo) = cx_w(box_t), cx_w(box_o)
    s0 = max(2.5, 1.2 * min_w / min(wt, wo))
    n = np.round(0.5 * (ct + co + 1.0 - 0.5 * s0 * (wt + wo)))
    return float((ct + co + 1.0 - 2.0 * n) / (0.5 * (wt + wo)))


def test_backends_agree_where_a_window_edge_falls_between_them(exported):
    """The worst case for a discrete choice in resampling: the refinement window and
    then the pose crop placed so that their left edges, computed from the PyTorch and
    from the ONNX Runtime boxes, lie on the two sides of an integer pixel coordinate
    (and shrink at least 2x). The two pipelines must still agree to float level."""
    from dataclasses import replace

    from satpose.geometry import crop_window

    run, onnx_dir, _ = exported
    torch_p, ort_p = Predictor.from_run(run), Predictor.from_export(onnx_dir, threads=1)
    imgs = make_images(6, seed=5)
    base = torch_p.pipeline.settings
    ref, got = torch_p.infer(imgs), ort_p.infer(imgs)
    i = int(np.argmin(np.abs(ref["box_coarse"][:, [0, 2]].mean(1) - SIZE[0] / 2)))
    aspect = base.det_wh[0] / base.det_wh[1]
    s_ref = _scale_between(ref["box_coarse"][i], got["box_coarse"][i], aspect, 2 * base.det_wh[0])
    settings = replace(base, refine_scale=s_ref)
    for p in (torch_p, ort_p):
        p.pipeline.settings = settings
    ref, got = torch_p.infer(imgs), ort_p.infer(imgs)
    s_crop = _scale_between(ref["box"][i], got["box"][i], 1.0, 2 * base.crop_wh[0])
    settings = replace(settings, crop_scale=s_crop)
    for p in (torch_p, ort_p):
        p.pipeline.settings = settings
    ref, got = torch_p.infer(imgs), ort_p.infer(imgs)
    # the construction holds: each window's left edge straddles an integer
    for key, size, scale in (("box_coarse", base.det_wh, s_ref), ("box", base.crop_wh, s_crop)):
        x0 = [crop_window(r[key][i], size, scale=scale).x0 for r in (ref, got)]
        assert np.floor(x0[0]) != np.floor(x0[1]) and x0[0] > 20, (key, x0)
    assert_agree(got, ref)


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


def test_keypoint_head_exports_and_decodes_the_same(tmp_path):
    """Both heads exported, with test-time augmentation: ONNX Runtime's heatmaps give
    the PyTorch keypoints, and the JSON lists both heads' outputs. (PnP poses are
    compared on trained networks by bench/bench_onnx.py: RANSAC on an untrained
    network's random keypoints is chaotic.)"""
    from satpose.inference.export import export_run

    heads = {"model.pose.heads": ["transformer", "keypoints"], "model.pose.input_size": [64, 64]}
    tta = {"model.detector.tta_flips": True, "model.pose.keypoints.tta_turns": 4}
    run = make_untrained_run(tmp_path / "run", **heads, **tta)
    res = export_run(run, tmp_path / "onnx", exporter="torchscript")
    assert res.max_abs_diff < 1e-4
    info = OB.ExportInfo.read(tmp_path / "onnx")
    meta = json.loads((tmp_path / "onnx" / OB.EXPORT_FILE).read_text())
    assert list(meta["pose"]["outputs"]) == ["t", "q", "heatmaps"]
    assert info.settings.pose_input == (64, 64)
    assert info.settings.detector_flips and info.settings.pose_turns == 4
    imgs = make_images(6)
    ref = Predictor.from_run(run).infer(imgs)
    got = Predictor.from_export(tmp_path / "onnx", threads=1).infer(imgs)
    assert ref["keypoints"].shape == (6, 11, 2) and set(ref["poses"]) == {
        "transformer",
        "keypoints",
        "fused",
    }
    np.testing.assert_allclose(got["keypoints"], ref["keypoints"], atol=2e-2, rtol=0)
    np.testing.assert_allclose(
        got["keypoint_confidence"], ref["keypoint_confidence"], atol=1e-4, rtol=0
    )
    t_ref, t_got = ref["poses"]["transformer"], got["poses"]["transformer"]
    np.testing.assert_allclose(t_got[1], t_ref[1], atol=R_TOL[0], rtol=R_TOL[1])


def test_predict_on_an_export_runs_without_torch(exported, tmp_path):
    _, onnx_dir, _ = exported
    paths = []
    for k, img in enumerate(make_images(3, size=(240, 150))):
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
    ort = Predictor.load(onnx_dir, hist_match=True)
    direct = ort.predict([cv2.imread(str(paths[0]), 0)])[0]
    # batch of 3 in the CLI vs batch of 1 here: the same up to float32 reassociation
    np.testing.assert_allclose(doc["predictions"][0]["r"], direct.r, atol=1e-4)
    # the export's camera, as recorded (scaled to each image when decoding)
    assert doc["camera"] == CAM.to_dict()


def test_hist_match_uses_the_exported_histogram(exported):
    run, onnx_dir, _ = exported
    img = make_images(1, size=(64, 40))[0]
    m = train_matcher(onnx_dir)
    np.testing.assert_array_equal(m(img), train_matcher(run)(img))
    assert not np.array_equal(m(img), img)
    (onnx_dir / "train_histogram.json").rename(onnx_dir / "hist.bak")
    try:
        with pytest.raises(SatposeError, match="no training histogram"):
            train_matcher(onnx_dir)
    finally:
        (onnx_dir / "hist.bak").rename(onnx_dir / "train_histogram.json")


def test_a_bad_export_folder_is_a_one_line_error(tmp_path):
    with pytest.raises(SatposeError, match="satpose_export.json: cannot read"):
        OB.ExportInfo.read(tmp_path)
    (tmp_path / OB.EXPORT_FILE).write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(SatposeError, match="not a satpose ONNX export"):
        OB.ExportInfo.read(tmp_path)
    (tmp_path / OB.EXPORT_FILE).write_text(json.dumps({"format": OB.EXPORT_FORMAT}))
    with pytest.raises(SatposeError, match="missing or bad field"):
        OB.ExportInfo.read(tmp_path)
    assert not OB.is_export(tmp_path / "nowhere")


def test_decoding_thresholds_travel_in_the_export(tmp_path):
    """The keypoint decoding's thresholds of the run's config (here: no keypoint is
    confident enough for PnP) reach the PyTorch pipeline of the run and, through
    ``satpose_export.json``, the ONNX Runtime pipeline of its export: both decode the
    same way, and both change the same way with looser thresholds. An export without
    them (older) decodes with the defaults."""
    from dataclasses import replace

    from satpose.inference.decode import KeypointSettings
    from satpose.inference.export import export_run

    strict = {"model.pose.keypoints.min_confidence": 1.0, "model.pose.keypoints.min_inliers": 7}
    heads = {"model.pose.heads": ["transformer", "keypoints"], "model.pose.input_size": [64, 64]}
    run = make_untrained_run(tmp_path / "run", **heads, **strict)
    export_run(run, tmp_path / "onnx", exporter="torchscript", check=False)
    meta = json.loads((tmp_path / "onnx" / OB.EXPORT_FILE).read_text())
    want = KeypointSettings(min_confidence=1.0, min_inliers=7)
    assert meta["pose"]["decoding"] == want.to_dict()
    preds = [Predictor.from_run(run), Predictor.from_export(tmp_path / "onnx", threads=1)]
    assert [p.pipeline.settings.keypoints for p in preds] == [want, want]
    imgs = make_images(4)
    for p in preds:
        res = p.infer(imgs)
        assert list(res["method"]) == ["transformer"] * 4 and not res["pnp_ok"].any()
        np.testing.assert_array_equal(res["r"], res["poses"]["transformer"][1])
    loose = KeypointSettings(min_confidence=0.0, ransac_crop_px=1e4, min_inliers=4)
    loose = replace(loose, max_t_disagreement=1e9)  # every keypoint an inlier, any range
    methods = []
    for p in preds:
        p.pipeline.settings = replace(p.pipeline.settings, keypoints=loose)
        res = p.infer(imgs)
        assert res["pnp_ok"].all()
        methods.append(list(res["method"]))
    assert methods[0] == methods[1] == ["fused"] * 4
    del meta["pose"]["decoding"]  # an export written before the thresholds were in it
    assert OB.PipelineSettings.from_export(meta).keypoints == KeypointSettings()
