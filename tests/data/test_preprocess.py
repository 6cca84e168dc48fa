"""Preprocessing: intensity, blur and noise, segmentation, histogram matching."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from satpose.data.boxes import mask_bbox
from satpose.data.preprocess import (
    HistogramMatcher,
    add_white_noise,
    gaussian_blur,
    histogram_match,
    segment_spacecraft,
    synthetic_camera_effects,
    to_float,
)


def test_to_float_range_and_dtype() -> None:
    x = to_float(np.array([[0, 51, 255]], dtype=np.uint8))
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, [[0.0, 0.2, 1.0]], atol=1e-7)


def test_gaussian_blur_impulse_has_sigma() -> None:
    img = np.zeros((41, 41), np.float32)
    img[20, 20] = 1.0
    out = gaussian_blur(img, 1.0)
    assert out.sum() == pytest.approx(1.0, abs=1e-5)
    yy, xx = np.mgrid[:41, :41]
    var_x = float((out * (xx - 20) ** 2).sum())
    assert var_x == pytest.approx(1.0, abs=0.02)
    assert np.array_equal(gaussian_blur(img, 0.0), img)


def test_white_noise_variance_and_clip() -> None:
    img = np.full((400, 400), 0.5, np.float32)
    out = add_white_noise(img, 0.0022, np.random.default_rng(0))
    assert out.var() == pytest.approx(0.0022, rel=0.05)
    assert abs(float(out.mean()) - 0.5) < 1e-3
    again = add_white_noise(img, 0.0022, np.random.default_rng(0))
    assert np.array_equal(out, again)
    black = add_white_noise(np.zeros((50, 50), np.uint8), 0.0022, np.random.default_rng(1))
    assert black.min() >= 0.0 and black.max() <= 1.0 and black.min() == 0.0
    fx = synthetic_camera_effects(np.full((64, 64), 128, np.uint8), np.random.default_rng(2))
    assert fx.dtype == np.float32 and fx.min() >= 0.0 and fx.max() <= 1.0


def test_histogram_match_and_matcher() -> None:
    rng = np.random.default_rng(0)
    src = np.clip(rng.normal(60, 15, (120, 160)), 0, 255).astype(np.uint8)
    ref = np.clip(rng.normal(150, 30, (120, 160)), 0, 255).astype(np.uint8)
    out = histogram_match(src, ref)
    assert out.dtype == np.uint8 and out.shape == src.shape
    assert abs(float(out.mean()) - float(ref.mean())) < 2.0
    assert abs(float(out.std()) - float(ref.std())) < 2.0
    refs = [np.clip(rng.normal(150, 30, (120, 160)), 0, 255).astype(np.uint8) for _ in range(4)]
    m = HistogramMatcher.from_images(refs)
    out2 = m(src)
    assert abs(float(out2.mean()) - 150) < 2.0 and abs(float(out2.std()) - 30) < 2.0
    # order preserved (monotone map) and round trip through a dict
    assert np.all(np.diff(m.lut(src).astype(int)) >= 0)
    m2 = HistogramMatcher.from_dict(m.to_dict())
    assert np.array_equal(m2(src), out2)
    # an image matched to its own histogram is unchanged (up to one gray level)
    self_m = HistogramMatcher.from_images([src])
    assert np.abs(self_m(src).astype(int) - src.astype(int)).max() <= 1
    # with one reference it agrees with scikit-image's match_histograms
    one = HistogramMatcher.from_images([ref])(src).astype(int)
    assert np.abs(one - out.astype(int)).mean() < 0.6
    with pytest.raises(ValueError):
        HistogramMatcher.from_images([])


def test_segment_synthetic_polygon_on_black() -> None:
    rng = np.random.default_rng(0)
    img = np.zeros((300, 480), np.float32)
    poly = np.array([[200, 100], [290, 120], [280, 200], [190, 180]], np.int32)
    cv2.fillPoly(img, [poly], 0.6)
    cv2.fillPoly(img, [np.array([[200, 100], [240, 110], [235, 150]], np.int32)], 0.2)
    truth = np.zeros(img.shape, np.uint8)
    cv2.fillPoly(truth, [poly], 1)
    noisy = add_white_noise(gaussian_blur(img, 1.0), 0.0022, rng)
    m = segment_spacecraft(noisy)
    iou = (m & (truth > 0)).sum() / (m | (truth > 0)).sum()
    assert iou > 0.9
    b = mask_bbox(m)
    assert b is not None and np.all(np.abs(np.asarray(b) - [189.5, 99.5, 290.5, 200.5]) <= 3)


def _renderer():
    try:
        from satpose.geometry import Camera
        from satpose.render.renderer import Renderer

        cam = Camera.speed().scaled(480, 300)
        return Renderer(cam), cam
    except Exception as e:  # no OpenGL context here: the synthetic test above still runs
        pytest.skip(f"renderer unavailable: {e}")


def test_segment_rendered_black_background_against_true_mask() -> None:
    from satpose.render.scene import sample_pose, sample_scene

    renderer, cam = _renderer()
    rng = np.random.default_rng(0)
    ious = []
    for _ in range(10):
        q, r = sample_pose(rng, cam)
        img, mask = renderer.render(q, r, sample_scene(rng, cam, earth_share=0.0))
        m, t = segment_spacecraft(img), mask > 0
        ious.append((m & t).sum() / max((m | t).sum(), 1))
    renderer.release()
    # measured about 0.69 mean on this renderer's black-sky images (dark, back-lit
    # faces are missed); a regression shows up as a drop well below that
    assert np.mean(ious) > 0.55
    assert np.median(ious) > 0.55
