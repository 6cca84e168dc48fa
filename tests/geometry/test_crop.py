"""Crop windows (satpose.geometry.crop): the full-image <-> crop maps, the window
about a box, and the resampling of the window."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.geometry.crop import CropTransform, apply_crop, crop_box, crop_window


@settings(max_examples=50, deadline=None)
@given(
    x0=st.floats(-500, 2000),
    y0=st.floats(-500, 1200),
    w=st.floats(5, 3000),
    out=st.sampled_from([(128, 128), (160, 128), (256, 160)]),
)
def test_crop_maps_are_inverse_and_match_matrix(x0, y0, w, out) -> None:
    crop = CropTransform(x0, y0, w, w * out[1] / out[0], *out)
    uv = np.array([[10.0, 20.0], [1919.0, 1199.0], [x0, y0]])
    np.testing.assert_allclose(crop.to_full(crop.to_crop(uv)), uv, atol=1e-7)
    M = crop.matrix
    np.testing.assert_allclose(uv @ M[:, :2].T + M[:, 2], crop.to_crop(uv), atol=1e-7)
    Mi = crop.inverse_matrix
    c = crop.to_crop(uv)
    np.testing.assert_allclose(c @ Mi[:, :2].T + Mi[:, 2], uv, atol=1e-6)
    # window edges map to the crop's outer pixel edges
    np.testing.assert_allclose(crop.to_crop(np.array([x0 - 0.5, y0 - 0.5])), [-0.5, -0.5])


def test_crop_window_keeps_aspect_and_contains_box() -> None:
    box = np.array([100.0, 200.0, 300.0, 260.0])
    crop = crop_window(box, (160, 128), scale=1.25)
    assert crop.width / crop.height == pytest.approx(160 / 128)
    assert crop.width == pytest.approx(250.0)  # 1.25 * max(200, 60 * 1.25)
    np.testing.assert_allclose(crop.center, [200.0, 230.0])
    cb = crop_box(box, crop)
    assert cb[0] >= -0.5 and cb[2] <= 159.5 and cb[1] >= -0.5 and cb[3] <= 127.5
    rng = np.random.default_rng(0)
    for _ in range(100):
        j = crop_window(box, (160, 128), jitter=(0.1, 0.2), rng=rng)
        assert 250.0 / 1.2 - 1e-9 <= j.width <= 250.0 * 1.2 + 1e-9
        assert abs(j.center[0] - 200.0) <= 0.1 * j.width + 1e-9
        assert j.width / j.height == pytest.approx(160 / 128)


@pytest.mark.parametrize("window", [60.0, 150.0, 700.0])  # zoom in, mild, 4x area-downsample
def test_apply_crop_puts_points_where_the_transform_says(window: float) -> None:
    img = np.zeros((600, 900), np.float32)
    step = window / 5.0  # dots about 25 crop pixels apart at every zoom
    ii, jj = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3))
    pts = np.rint(
        np.stack([400 + step * ii.ravel() + 0.3 * jj.ravel(), 300 + step * jj.ravel()], 1)
    )
    for u, v in pts:
        cv2.circle(img, (int(u), int(v)), 3, 1.0, -1)
    crop = crop_window(np.array([390.0, 290.0, 410.0, 310.0]), (128, 128), scale=window / 20)
    out = apply_crop(img, crop)
    assert out.shape == (128, 128)
    cp = crop.to_crop(pts)
    r = max(3, int(4 * crop.scale) + 2)
    gap = np.linalg.norm(cp[:, None] - cp[None], axis=-1) + np.eye(len(cp)) * 1e9
    usable = np.all((cp > r + 1) & (cp < 127 - r), axis=1) & (gap.min(1) > 2 * r + 4)
    assert usable.sum() >= 9
    for p in cp[usable]:
        # the intensity-weighted centroid around the expected place is at it
        y0, x0 = int(round(p[1])), int(round(p[0]))
        patch = out[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1]
        yy, xx = np.mgrid[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1]
        assert patch.sum() > 0
        c = np.array([(patch * xx).sum(), (patch * yy).sum()]) / patch.sum()
        assert np.linalg.norm(c - p) < 0.25 + 0.5 * crop.scale


def test_apply_crop_pads_outside_with_zero() -> None:
    img = np.full((100, 100), 200, np.uint8)
    crop = crop_window(np.array([-60.0, -60.0, 20.0, 20.0]), (64, 64), scale=1.0)
    out = apply_crop(img, crop)
    assert out.dtype == np.uint8
    assert out[0, 0] == 0 and out[-1, -1] == 200
