"""The one inference pipeline on stand-in backends (numpy functions): settings from a
config and from an export agree, the stages see what they should, decoding is a
replaceable step over named outputs, and a float-level change of the detector's
boxes stays float-level in the poses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from satpose.errors import SatposeError
from satpose.geometry import Camera, pose_box
from satpose.inference.decode import decode_transformer
from satpose.inference.pipeline import Backend, Pipeline, PipelineSettings, snapped
from satpose.tango import KEYPOINTS

CAM = Camera.speed().scaled(960, 600)
SETTINGS = PipelineSettings((80, 128), (48, 48), 1.25, refine_passes=1, refine_scale=2.0)


def centroid_detector(x: np.ndarray) -> np.ndarray:
    """The normalised box of mean +- 2 std of the input's intensity-weighted pixels: a
    smooth function of the input, as a network is."""
    _, _, h, w = x.shape
    v, u = np.mgrid[0:h, 0:w]
    out = []
    for img in x[:, 0].astype(np.float64):
        m = img.sum()
        cu, cv = (img * u).sum() / m, (img * v).sum() / m
        su = np.sqrt((img * (u - cu) ** 2).sum() / m)
        sv = np.sqrt((img * (v - cv) ** 2).sum() / m)
        box = [cu - 2 * su, cv - 2 * sv, cu + 2 * su, cv + 2 * sv]
        out.append((np.asarray(box) + 0.5) / [w, h, w, h])
    return np.asarray(out)


def moment_pose(x: np.ndarray) -> dict[str, np.ndarray]:
    """Crop-relative outputs from the crop's moments (smooth in the crop), plus an extra
    named output that a decoder may use."""
    _, _, h, w = x.shape
    v, u = np.mgrid[0:h, 0:w]
    m = x[:, 0].sum(axis=(1, 2))
    du = (x[:, 0] * u).sum(axis=(1, 2)) / m / w - 0.5
    dv = (x[:, 0] * v).sum(axis=(1, 2)) / m / h - 0.5
    t = np.stack([du, dv, np.log(m / (h * w)) + 2.0], 1)
    q = np.stack([np.ones_like(du), du, dv, 0.1 * np.ones_like(du)], 1)
    return {"t": t, "q": q, "heatmap": x[:, 0, ::8, ::8]}


def scene(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = rng.integers(0, 20, (600, 960)).astype(np.float64)
        cu, cv, r = rng.uniform(250, 700), rng.uniform(180, 420), rng.uniform(40, 150)
        v, u = np.mgrid[0:600, 0:960]
        img += 200 * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * r**2))
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def test_settings_from_config_and_export_agree(tiny_config):
    cfg = tiny_config(
        **{
            "model.detector.refine_passes": 1,
            "model.detector.refine_scale": 2.0,
            "model.detector.min_confidence": 0.25,
            "model.detector.tta_flips": True,
            "model.pose.keypoints.tta_turns": 2,
            "model.pose.keypoints.retry_crop_scales": [1.1, 1.5],
            "model.pose.keypoints.retry_coarse_scales": [1.25],
            "model.pose.keypoints.recrop": True,
            "data.crop_scale": 1.3,
        }
    )
    s = PipelineSettings.from_config(cfg)
    export = {
        "detector": {
            "input_size": [48, 80], "refine_passes": 1, "refine_scale": 2.0, "tta_flips": True
        },
        "pose": {
            "input_size": [48, 48], "tta_turns": 2, "retry_crop_scales": [1.1, 1.5], "recrop": True,
            "retry_coarse_scales": [1.25],
        },
        "crop_scale": 1.3,
    }  # fmt: skip
    assert PipelineSettings.from_export(export) == s
    assert s.detector_flips and s.pose_turns == 2 and s.retry_crop_scales == (1.1, 1.5)
    assert s.recrop and s.retry_coarse_scales == (1.25,)
    assert s.det_wh == (80, 48) and s.crop_wh == (48, 48)
    # exports that predate refinement: no passes
    old = {**export, "detector": {"input_size": [48, 80]}, "pose": {"input_size": [48, 48]}}
    s_old = PipelineSettings.from_export(old)
    assert s_old.refine_passes == 0 and not s_old.detector_flips and s_old.pose_turns == 1
    assert s_old.retry_crop_scales == () == s_old.retry_coarse_scales and not s_old.recrop


def test_stages_see_the_inputs_they_should():
    seen: dict[str, list] = {"det": [], "pose": []}

    def det(x):
        seen["det"].append(x.shape)
        return centroid_detector(x)

    def pose(x):
        seen["pose"].append(x.shape)
        return moment_pose(x)

    imgs = scene(3)
    res = Pipeline(Backend(det, pose), SETTINGS).infer(imgs, CAM)
    assert seen["det"] == [(3, 1, 80, 128)] * 2 and seen["pose"] == [(3, 1, 48, 48)]
    assert res["q"].shape == (3, 4) and res["r"].shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(res["q"], axis=1), 1.0)
    assert np.all(res["det_ms"] > 0) and np.all(res["pose_ms"] > 0)
    # the refinement pass sees the full-resolution window: a box that differs
    assert np.abs(res["box"] - res["box_coarse"]).max() > 0.5
    none = Pipeline(Backend(det, pose), replace(SETTINGS, refine_passes=0)).infer(imgs, CAM)
    np.testing.assert_array_equal(none["box"], none["box_coarse"])
    np.testing.assert_allclose(none["box_coarse"], res["box_coarse"])


def test_decoding_is_replaceable_and_gets_every_named_output():
    got = {}

    def decode(outputs, crops, cameras):
        got.update(outputs=dict(outputs), crops=list(crops), cameras=list(cameras))
        q, r = decode_transformer(outputs, crops, cameras)
        return {"q": q, "r": r}

    imgs = scene(2)
    small = [im[::2, ::2].copy() for im in imgs]  # a 480x300 image: the camera is scaled
    pipe = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS, decode=decode)
    res = pipe.infer([imgs[0], small[1]], CAM)
    assert set(got["outputs"]) == {"t", "q", "heatmap"}
    assert [c.size for c in got["cameras"]] == [(960, 600), (480, 300)]
    assert [(c.out_w, c.out_h) for c in got["crops"]] == [(48, 48)] * 2
    ref = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS).infer([imgs[0]], CAM)
    np.testing.assert_allclose(res["r"][0], ref["r"][0])


def test_matcher_inputs_and_empty_batches():
    pipe = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS)
    imgs = scene(1)
    calls = []

    def matcher(im):
        calls.append(im.shape)
        return im

    pipe.infer(imgs, CAM, matcher=matcher)
    assert calls == [(600, 960)]
    empty = pipe.infer([], CAM)
    assert empty["q"].shape == (0, 4) and empty["box_coarse"].shape == (0, 4)
    with pytest.raises(SatposeError, match="grayscale"):
        pipe.infer([np.zeros((60, 96, 3), np.uint8)], CAM)


@pytest.mark.parametrize("seed", range(4))
def test_float_level_box_changes_stay_float_level(seed):
    """Two detectors whose boxes differ by 2e-7 (normalised; a backend's float
    rounding): the boxes and poses differ by a like amount."""
    imgs = scene(3, seed)

    def nudged(sign):
        def det(x):
            return centroid_detector(x) + sign * 1e-7

        return Pipeline(Backend(det, moment_pose), SETTINGS)

    a, b = nudged(-1).infer(imgs, CAM), nudged(1).infer(imgs, CAM)
    assert np.abs(a["box"] - b["box"]).max() < 1e-3
    assert np.abs(a["q"] - b["q"]).max() < 1e-6
    np.testing.assert_allclose(a["r"], b["r"], rtol=1e-5, atol=1e-6)


def test_images_without_a_pnp_pose_are_cropped_again():
    """``retry_crop_scales``: only the images whose PnP failed are cropped again, at
    each scale in turn, and every per-image output of the first PnP pose replaces
    theirs (a stand-in decoder: PnP "finds" a pose when the window is wider than the
    image's threshold; images are told apart by their crops' centres)."""
    calls, centres = [], []
    need = np.array([0.0, 0.0, 1e9])  # image 0 at once, image 1 (below) on a retry, 2 never

    def decode(outputs, crops, cameras):
        w = np.array([c.width for c in crops])
        c = np.array([[c.x0 + c.width / 2, c.y0 + c.height / 2] for c in crops])
        if not centres:
            centres.extend(c)
        ids = np.linalg.norm(c[:, None] - np.array(centres)[None], axis=-1).argmin(1)
        calls.append(ids.tolist())
        ok = w > need[ids]
        q = np.tile([1.0, 0.0, 0.0, 0.0], (len(w), 1))
        r = np.c_[w, ids, np.ones(len(w))]
        return {
            "q": q, "r": r, "method": np.where(ok, "fused", "transformer").astype(object),
            "pnp_ok": ok, "reproj_px": np.where(ok, 1.0, np.nan),
            "poses": {"fused": (q, r), "keypoints": (q, np.where(ok[:, None], r, np.nan))},
        }  # fmt: skip

    imgs = scene(3)
    pipe = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS, decode=decode)

    def run(scales):
        calls.clear()
        return replace(pipe, settings=replace(SETTINGS, retry_crop_scales=scales)).infer(imgs, CAM)

    width = run(())["r"][:, 0]
    need[1] = 1.4 * width[1]  # found in a crop 1.6x as wide (scale 2.0), not 1.2x (1.5)
    base = run(())
    assert calls == [[0, 1, 2]] and list(base["method"]) == ["fused"] + ["transformer"] * 2
    got = run((1.5, 2.0))
    assert calls == [[0, 1, 2], [1, 2], [1, 2]]  # 1 found at 2.0; 2 tried at both
    assert list(got["method"]) == ["fused", "fused", "transformer"]
    assert got["pnp_ok"].tolist() == [True, True, False]
    assert got["retry"].tolist() == [0, 2, 0] and base["retry"].tolist() == [0, 0, 0]
    assert got["reproj_px"][1] == 1.0 and np.isnan(got["reproj_px"][2])
    np.testing.assert_allclose(got["r"][1], [width[1] * 2.0 / 1.25, 1, 1])
    np.testing.assert_allclose(got["poses"]["keypoints"][1][1], got["r"][1])
    np.testing.assert_array_equal(got["r"][[0, 2]], base["r"][[0, 2]])
    assert np.isnan(got["poses"]["keypoints"][1][2]).all()


def test_images_still_without_a_pose_are_cropped_about_the_coarse_box():
    """``retry_coarse_scales``: after the retries about the refined box, the images
    still without a PnP pose are cropped about the detector's coarse (pass-0) box
    (a stand-in decoder that "finds" a pose only in a crop centred on image 1's coarse
    box; crops are told apart by their centres)."""
    imgs = scene(3)
    first = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS).infer(imgs, CAM)
    centre = lambda b: (b[..., :2] + b[..., 2:]) / 2  # noqa: E731
    candidates = np.r_[centre(snapped(first["box"])), centre(snapped(first["box_coarse"]))]
    assert np.abs(candidates[:3] - candidates[3:]).max() > 2.0  # the two boxes differ
    calls = []

    def decode(outputs, crops, cameras):
        c = np.array([[cr.x0 + cr.width / 2, cr.y0 + cr.height / 2] for cr in crops])
        ids = np.linalg.norm(c[:, None] - candidates[None], axis=-1).argmin(1)
        calls.append(ids.tolist())
        ok = ids == 4  # image 1's coarse box
        q = np.tile([1.0, 0.0, 0.0, 0.0], (len(c), 1))
        r = np.c_[[cr.width for cr in crops], ids, np.ones(len(c))]
        return {
            "q": q, "r": r, "method": np.where(ok, "fused", "transformer").astype(object),
            "pnp_ok": ok, "reproj_px": np.where(ok, 1.0, np.nan),
            "poses": {"fused": (q, r), "keypoints": (q, np.where(ok[:, None], r, np.nan))},
        }  # fmt: skip

    settings = replace(SETTINGS, retry_crop_scales=(1.5,), retry_coarse_scales=(1.25, 2.0))
    got = Pipeline(Backend(centroid_detector, moment_pose), settings, decode=decode).infer(
        imgs, CAM
    )
    # refined boxes, the refined retry, the coarse boxes; then only 0 and 2 at 2.0
    assert calls == [[0, 1, 2], [0, 1, 2], [3, 4, 5], [3, 5]]
    assert list(got["method"]) == ["transformer", "fused", "transformer"]
    assert got["r"][1, 1] == 4 and got["pnp_ok"].tolist() == [False, True, False]
    assert got["retry"].tolist() == [0, 2, 0]  # the second retry: the coarse box at 1.25
    np.testing.assert_array_equal(got["box"], first["box"])  # the reported box is unchanged


def test_recrop_about_the_pose_box_keeps_the_lower_reprojection_error():
    """``recrop``: every image is cropped again about the box of its reported pose's
    projected keypoints; the second PnP pose is kept where its reprojection error is
    lower or the first was no PnP pose (a stand-in decoder whose errors are fixed per
    call), and ``box_pose`` is the box of the reported PnP pose, NaN elsewhere."""
    calls = []
    rp = [np.array([5.0, 1.0, np.nan]), np.array([2.0, 3.0, 4.0])]

    def decode(outputs, crops, cameras):
        k = len(calls)
        calls.append([(c.x0 + c.width / 2, c.y0 + c.height / 2) for c in crops])
        ok = np.isfinite(rp[k])
        q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
        r = np.c_[np.full(3, 0.1 * k), np.zeros(3), np.full(3, 10.0 + k)]
        return {
            "q": q, "r": r, "method": np.where(ok, "fused", "transformer").astype(object),
            "pnp_ok": ok, "reproj_px": rp[k],
            "poses": {"fused": (q, r), "keypoints": (q, np.where(ok[:, None], r, np.nan))},
        }  # fmt: skip

    imgs = scene(3)
    pipe = Pipeline(Backend(centroid_detector, moment_pose), SETTINGS, decode=decode)
    once = pipe.infer(imgs, CAM)
    assert len(calls) == 1 and np.isnan(once["box_pose"][2]).all()
    np.testing.assert_allclose(
        once["box_pose"][0], pose_box(KEYPOINTS, once["q"][0], once["r"][0], CAM)
    )
    calls.clear()
    got = replace(pipe, settings=replace(SETTINGS, recrop=True)).infer(imgs, CAM)
    assert len(calls) == 2
    # the second crops are centred on the first poses' boxes
    box0 = pose_box(KEYPOINTS, once["q"][0], once["r"][0], CAM)
    centre = ((box0[0] + box0[2]) / 2, (box0[1] + box0[3]) / 2)
    np.testing.assert_allclose(calls[1][0], centre, atol=1.0)
    np.testing.assert_array_equal(got["reproj_px"], [2.0, 1.0, 4.0])
    np.testing.assert_allclose(got["r"][:, 2], [11.0, 10.0, 11.0])
    assert list(got["method"]) == ["fused"] * 3
    assert got["retry"].tolist() == [0, 0, 1]  # image 2's pose only from the recrop
    # the two passes' PnP poses agree (the same q); image 2 had no first PnP pose
    np.testing.assert_allclose(got["recrop_deg"], [0.0, 0.0, 180.0], atol=1e-6)
    for i in range(3):
        np.testing.assert_allclose(
            got["box_pose"][i], pose_box(KEYPOINTS, got["q"][i], got["r"][i], CAM)
        )
    np.testing.assert_array_equal(got["box"], once["box"])  # the detector's box stays


def test_windows_are_placed_from_snapped_boxes():
    """Boxes that differ by float rounding (two backends) give the same windows."""
    from satpose.inference.pipeline import WINDOW_GRID_PX, refine_window, snapped

    box = np.array([100.3, 50.6, 180.2, 120.9])
    assert np.allclose(snapped(box) / WINDOW_GRID_PX, np.round(snapped(box) / WINDOW_GRID_PX))
    assert np.abs(snapped(box) - box).max() <= WINDOW_GRID_PX / 2
    a, b = refine_window(box, (256, 160), 1.4), refine_window(box + 1e-4, (256, 160), 1.4)
    assert a.as_array().tolist() == b.as_array().tolist()
    assert np.isnan(snapped(np.array([np.nan, 1.0, 2.0, 3.0]))[0])


@pytest.mark.parametrize("key", ["retry_crop_scales", "retry_coarse_scales"])
def test_retry_scales_out_of_range_name_their_key(key):
    from pydantic import ValidationError

    from satpose.model.config import KeypointHeadConfig

    assert getattr(KeypointHeadConfig(**{key: [0.5, 4.0]}), key) == (0.5, 4.0)
    with pytest.raises(ValidationError, match=key):
        KeypointHeadConfig(**{key: [1.1, 5.0]})
