"""Coarse-to-fine detection: window geometry, the box map back to the full image and
the detector's training windows."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.data.preprocess import to_float
from satpose.errors import SatposeError
from satpose.geometry import crop_box
from satpose.inference.pipeline import (
    PipelineSettings,
    detect_boxes,
    refine_window,
    window_box_to_full,
)
from satpose.model.detector import boxes_to_normalized
from satpose.training.torch_data import detector_window

DET_HW = (80, 128)  # the quick preset's detector input (h, w)


def _settings(passes: int) -> PipelineSettings:
    return PipelineSettings(DET_HW, (96, 96), 1.25, refine_passes=passes, refine_scale=2.0)


def _edges(profile: np.ndarray) -> tuple[float, float]:
    """Sub-pixel positions (input pixels) where a 0..1 profile crosses 0.5 upward
    and downward, by linear interpolation between the two samples about each."""
    above = profile >= 0.5
    j0 = int(np.argmax(above))
    j1 = len(profile) - 1 - int(np.argmax(above[::-1]))
    assert 0 < j0 <= j1 < len(profile) - 1, "object touches the input's edge"
    t0 = (0.5 - profile[j0 - 1]) / (profile[j0] - profile[j0 - 1])
    t1 = (profile[j1] - 0.5) / (profile[j1] - profile[j1 + 1])
    return j0 - 1 + t0, j1 + t1


class EdgeDetector:
    """Detector stand-in: the box of the bright rectangle in its input, normalised to
    the input's edges, from the 50 % crossings of the row / column maxima (exact for
    a bilinear upsampling of a sharp-edged rectangle). Its first call (the coarse
    pass) is shifted by ``offset`` (normalised), so that the test sees the
    refinement correct a wrong coarse box."""

    def __init__(self, offset=(0.0, 0.0, 0.0, 0.0)) -> None:
        self.offset = np.asarray(offset, dtype=np.float64)
        self.calls: list[tuple[int, ...]] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        assert x.dtype == np.float32 and x.ndim == 4 and x.shape[1] == 1
        self.calls.append(x.shape)
        _, _, h, w = x.shape
        out = []
        for img in x[:, 0].astype(np.float64):
            u0, u1 = _edges(img.max(axis=0))
            v0, v1 = _edges(img.max(axis=1))
            # crossings sit on the continuous edges; normalised x_n = (u + 0.5) / w
            out.append([(u0 + 0.5) / w, (v0 + 0.5) / h, (u1 + 0.5) / w, (v1 + 0.5) / h])
        box = np.asarray(out)
        if len(self.calls) == 1:
            box = box + self.offset
        return box


def _scene(width: int, height: int, px: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A black image with a white rectangle on pixels ``px`` (inclusive) and its true
    box: the rectangle's continuous edges, half a pixel outside the pixel centres."""
    c0, r0, c1, r1 = px
    img = np.zeros((height, width), np.uint8)
    img[r0 : r1 + 1, c0 : c1 + 1] = 255
    return img, np.array([c0 - 0.5, r0 - 0.5, c1 + 0.5, r1 + 0.5])


@pytest.mark.parametrize("px", [(150, 90, 173, 105), (61, 40, 80, 63), (230, 120, 259, 139)])
def test_refinement_maps_the_true_box_back(px):
    img, true = _scene(320, 200, px)
    off = np.array([4.0, -3.0, 4.0, -3.0]) / np.array([320, 200, 320, 200])  # ~4 px off
    det = EdgeDetector(offset=off)
    final, coarse = detect_boxes(det, [to_float(img)] * 2, _settings(1))
    assert det.calls == [(2, 1, 80, 128), (2, 1, 80, 128)]
    assert np.abs(coarse[0] - true).max() > 2.5  # the coarse pass really is off
    np.testing.assert_allclose(final[0], true, atol=0.05)
    np.testing.assert_allclose(final[1], final[0])


def test_zero_passes_is_the_coarse_box():
    img, true = _scene(320, 200, (150, 90, 173, 105))
    final, coarse = detect_boxes(EdgeDetector(), [to_float(img)], _settings(0))
    np.testing.assert_array_equal(final, coarse)
    np.testing.assert_allclose(final[0], true, atol=1.0)  # 2.5x downscaled: rough


def test_two_passes_stay_on_the_box():
    img, true = _scene(320, 200, (61, 40, 80, 63))
    det = EdgeDetector(offset=np.array([0.02, 0.02, 0.02, 0.02]))
    final, _ = detect_boxes(det, [to_float(img)], _settings(2))
    assert len(det.calls) == 3
    np.testing.assert_allclose(final[0], true, atol=0.05)


def test_refined_box_is_clipped_to_the_image():
    img, _ = _scene(320, 200, (150, 90, 173, 105))

    def wild(x: np.ndarray) -> np.ndarray:  # a detector that answers past the edges
        return np.tile([-3.0, -3.0, 4.0, 4.0], (x.shape[0], 1))

    final, _ = detect_boxes(wild, [to_float(img)], _settings(1))
    np.testing.assert_array_equal(final[0], [-0.5, -0.5, 319.5, 199.5])


def test_refine_window_shape_and_centre():
    box = np.array([100.0, 50.0, 124.0, 66.0])  # 24 x 16: larger side in 128:80 is 25.6
    c = refine_window(box, (128, 80), 2.0)
    assert c.width == pytest.approx(51.2) and c.height == pytest.approx(32.0)
    np.testing.assert_allclose(c.center, [112.0, 58.0])


@settings(max_examples=50, deadline=None)
@given(
    x=st.floats(0.0, 300.0),
    y=st.floats(0.0, 180.0),
    bw=st.floats(1.0, 120.0),
    bh=st.floats(1.0, 120.0),
    seed=st.integers(0, 2**31 - 1),
    lo=st.floats(0.2, 0.5),
)
def test_training_window_target_round_trips(x, y, bw, bh, seed, lo):
    """The detector's training target in a window (its own normalised coordinates)
    maps back to the true box, the box lies inside the window, and it fills the
    drawn fraction of the window's side."""
    fill = (lo, lo + 0.2)
    box = np.array([x, y, x + bw, y + bh])
    h, w = DET_HW
    win = detector_window(box, (w, h), fill, np.random.default_rng(seed))
    assert win.width / win.height == pytest.approx(w / h)
    target = boxes_to_normalized(crop_box(box, win), w, h)
    np.testing.assert_allclose(window_box_to_full(target, win), box, atol=1e-9)
    assert target.min() >= -1e-9 and target.max() <= 1 + 1e-9
    side = max((target[2] - target[0]), (target[3] - target[1]))
    side_px = max(max(bw, 1.0) / win.width, max(bh, 1.0) / win.height)
    assert side == pytest.approx(max(bw / win.width, bh / win.height))
    assert fill[0] - 1e-9 <= side_px <= fill[1] + 1e-9


def test_train_items_mix_windows_and_whole_images(tmp_path):
    """With ``refine_train_fraction`` the dataset yields windows about the true box
    (target inside, consistent with the window) for about that share of items."""
    import cv2

    from satpose.config import apply_overrides, load_preset
    from satpose.data.labels import Label
    from satpose.geometry import Camera
    from satpose.training.torch_data import PoseTrainDataset

    cam = Camera(400.0, 400.0, 159.5, 99.5, 320, 200)
    img, true = _scene(320, 200, (150, 90, 173, 105))
    cv2.imwrite(str(tmp_path / "a.png"), img)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    labels = [
        Label(f"a{i}.png", q, np.array([0.0, 0.0, 10.0]), extra={"bbox": true.tolist()})
        for i in range(40)
    ]
    cfg = apply_overrides(
        load_preset("quick"),
        {
            "model.detector.refine_train_fraction": 0.5,
            "model.detector.refine_train_fill": [0.2, 0.7],
            "model.detector.input_size": list(DET_HW),
            "data.augment.enabled": False,
        },
    )
    ds = PoseTrainDataset(labels, lambda lb: tmp_path / "a.png", cam, cfg, seed=3)
    full = boxes_to_normalized(true, 320, 200)
    n_win = 0
    for i in range(len(ds)):
        item = ds[i]
        b = item["det_box"].numpy().astype(np.float64)
        assert item["det_image"].shape == (1, *DET_HW)
        if np.allclose(b, full, atol=1e-6):
            continue
        n_win += 1
        side = max(b[2] - b[0], b[3] - b[1])
        assert 0.2 - 1e-4 <= side <= 0.7 + 1e-4
        # the bright pixels of the window lie inside the target box
        ys, xs = np.nonzero(item["det_image"][0].numpy() > 0.99)
        assert xs.size and (xs + 0.5).min() / DET_HW[1] >= b[0] - 1e-3
        assert (xs + 0.5).max() / DET_HW[1] <= b[2] + 1e-3
        assert (ys + 0.5).min() / DET_HW[0] >= b[1] - 1e-3
    assert 8 <= n_win <= 32
    ds_val = PoseTrainDataset(labels, lambda lb: tmp_path / "a.png", cam, cfg, seed=3, train=False)
    np.testing.assert_allclose(ds_val[0]["det_box"].numpy(), full, atol=1e-6)


@pytest.mark.parametrize(
    ("size", "px", "scale"),
    [((333, 211), (150, 90, 173, 105), 1.37), ((301, 187), (61, 40, 80, 63), 2.71)],
)
def test_refinement_is_exact_at_non_integer_scales(size, px, scale):
    """Windows whose scale to the detector input is no integer (nor a simple
    fraction) still map the window's box back onto the true box."""
    img, true = _scene(*size, px)
    det = EdgeDetector(offset=np.array([0.01, -0.01, 0.01, -0.01]))
    s = PipelineSettings(DET_HW, (96, 96), 1.25, refine_passes=1, refine_scale=scale)
    final, _ = detect_boxes(det, [to_float(img)], s)
    win = refine_window(final[0], s.det_wh, scale)
    assert win.scale != round(win.scale)
    np.testing.assert_allclose(final[0], true, atol=0.05)


def _with_confidence(conf: float, box=(0.4, 0.4, 0.6, 0.6)):
    def det(x: np.ndarray) -> np.ndarray:
        return np.tile([*box, conf], (x.shape[0], 1))

    return det


def test_confidence_is_the_least_over_the_passes_and_flags_below_the_threshold():
    from satpose.inference.pipeline import detect

    img = to_float(_scene(320, 200, (150, 90, 173, 105))[0])
    calls = iter([0.9, 0.3])

    def det(x: np.ndarray) -> np.ndarray:
        return _with_confidence(next(calls))(x)

    d = detect(det, [img], _settings(1))
    assert d.confidence[0] == pytest.approx(0.3) and not d.flagged[0]
    low = detect(_with_confidence(0.1), [img], _settings(1))
    assert low.flagged[0] and low.confidence[0] == pytest.approx(0.1)
    # a detector without a confidence (box_detector) is flagged only for bad boxes
    plain = detect(lambda x: np.tile([0.4, 0.4, 0.6, 0.6], (len(x), 1)), [img], _settings(1))
    assert np.isnan(plain.confidence[0]) and not plain.flagged[0]


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_an_unreadable_detector_output_is_flagged_and_replaced_by_the_whole_image(bad):
    from satpose.inference.pipeline import detect

    img = to_float(_scene(320, 200, (150, 90, 173, 105))[0])
    for passes in (0, 1):
        d = detect(_with_confidence(0.9, box=(bad, 0.4, 0.6, 0.6)), [img], _settings(passes))
        assert d.flagged[0]
        np.testing.assert_array_equal(d.box[0], [-0.5, -0.5, 319.5, 199.5])
    empty = detect(_with_confidence(0.9, box=(0.6, 0.4, 0.6, 0.6)), [img], _settings(0))
    assert empty.flagged[0]
    with pytest.raises(SatposeError, match="detector output of shape"):
        detect(lambda x: np.zeros((len(x), 3)), [img], _settings(0))


def test_predict_json_reports_the_confidence_and_flags_a_blank_image(tmp_path):
    """An image without a spacecraft (the stand-in detector's confidence is its
    input's contrast) is flagged in predict's JSON, never an error; a detector
    without a confidence writes null."""
    import json

    from satpose.geometry import Camera
    from satpose.inference.pipeline import Backend, Pipeline
    from satpose.inference.predict import Predictor, write_predictions

    def contrast_detector(x: np.ndarray) -> np.ndarray:
        conf = np.clip(x.max(axis=(1, 2, 3)) - x.mean(axis=(1, 2, 3)), 0, 1)
        return np.column_stack([np.tile([0.4, 0.4, 0.6, 0.6], (len(x), 1)), conf])

    def pose(x: np.ndarray) -> dict[str, np.ndarray]:
        n = len(x)
        return {"t": np.tile([0.0, 0.0, 2.0], (n, 1)), "q": np.tile([1.0, 0, 0, 0], (n, 1))}

    cam = Camera(400.0, 400.0, 159.5, 99.5, 320, 200)
    scene = _scene(320, 200, (150, 90, 173, 105))[0]
    blank = np.full((200, 320), 3, np.uint8)
    for det, confs, flags in (
        (
            contrast_detector,
            [pytest.approx(1.0, abs=0.05), pytest.approx(0.0, abs=1e-6)],
            [False, True],
        ),
        (lambda x: contrast_detector(x)[:, :4], [None, None], [False, False]),
    ):
        pipe = Pipeline(Backend(det, pose), _settings(1))
        preds = Predictor(pipe, cam).predict([scene, blank])
        for p, name in zip(preds, ("a.png", "b.png"), strict=True):
            p.filename = name
        write_predictions(tmp_path / "out", preds, cam)
        doc = json.loads((tmp_path / "out.json").read_text())
        assert [p["confidence"] for p in doc["predictions"]] == confs
        assert [p["flagged"] for p in doc["predictions"]] == flags
        assert all(np.isfinite(p["q"]).all() for p in doc["predictions"])


def test_train_items_carry_the_mask_resampled_like_the_detector_input(tmp_path):
    """With the edge detector's mask head the items hold the mask cut and resized the
    same way as the image (whole image or window); a label without a mask file gives
    an invalid, empty one."""
    import cv2

    from satpose.config import apply_overrides, load_preset
    from satpose.data.labels import Label
    from satpose.geometry import Camera
    from satpose.training.torch_data import PoseTrainDataset

    cam = Camera(400.0, 400.0, 159.5, 99.5, 320, 200)
    img, true = _scene(320, 200, (150, 90, 173, 105))
    cv2.imwrite(str(tmp_path / "a.png"), img)
    cv2.imwrite(str(tmp_path / "m.png"), img)  # the rectangle is its own mask
    q = np.array([1.0, 0.0, 0.0, 0.0])
    labels = [
        Label(f"a{i}.png", q, np.array([0.0, 0.0, 10.0]), extra={"bbox": true.tolist()})
        for i in range(12)
    ]
    over = {
        "model.detector.name": "edge_detector",
        "model.detector.levels": [1, 2, 3, 4],
        "model.detector.mask_head": True,
        "model.detector.refine_train_fraction": 0.5,
        "data.augment.enabled": False,
    }
    cfg = apply_overrides(load_preset("quick"), over)

    def dataset(mask_name: str) -> PoseTrainDataset:
        image, mask = (lambda lb: tmp_path / "a.png"), (lambda lb: tmp_path / mask_name)
        return PoseTrainDataset(labels, image, cam, cfg, seed=3, mask_path=mask)

    ds = dataset("m.png")
    for i in range(len(ds)):
        item = ds[i]
        assert item["det_mask"].dtype == torch.float16 and bool(item["det_mask_valid"])
        np.testing.assert_allclose(
            item["det_mask"].float().numpy(), item["det_image"].numpy(), atol=5e-3
        )  # 8-bit windows, a float16 mask
    ds_none = dataset("missing.png")
    assert not bool(ds_none[0]["det_mask_valid"]) and float(ds_none[0]["det_mask"].sum()) == 0.0
