"""apply_crop's resampling: OpenCV's INTER_AREA where the window shrinks, exact bilinear
where it enlarges, and a continuous function of the window everywhere (the two
inference backends' windows differ by float rounding)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import map_coordinates

from satpose.geometry.crop import CropTransform, apply_crop


def _noise(h: int = 300, w: int = 480, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((h, w)).astype(np.float32)


@pytest.mark.parametrize(("out_w", "out_h"), [(96, 60), (128, 80), (48, 30), (480, 300)])
def test_whole_image_is_opencv_area_resize(out_w, out_h):
    """The window of the whole image at integer and non-integer ratios (5, 3.75, 10, 1)."""
    img = _noise()
    got = apply_crop(img, CropTransform(0.0, 0.0, 480.0, 300.0, out_w, out_h))
    ref = cv2.resize(img, (out_w, out_h), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(got, ref, atol=2e-6)


def test_enlarging_is_bilinear_interpolation():
    img = _noise()
    crop = CropTransform(100.3, 50.8, 40.0, 40.0, 96, 96)
    got = apply_crop(img, crop)
    jj, ii = np.meshgrid(np.arange(96.0), np.arange(96.0))
    uv = crop.to_full(np.stack([jj, ii], -1))
    ref = map_coordinates(img.astype(np.float64), [uv[..., 1], uv[..., 0]], order=1)
    np.testing.assert_allclose(got, ref, atol=2e-6)


@pytest.mark.parametrize(
    ("x0", "width"),
    [
        (100.0, 192.0),  # where a floor(width / 96) pre-averaging factor goes 1 -> 2
        (100.0, 288.0),  # ... 2 -> 3 (the former code jumped by 0.19 here)
        (100.0, 150.0),  # the left edge on an integer
        (100.5, 240.0),  # on a pixel centre: a floor(x0) grid moves (formerly 0.24)
    ],
)
def test_output_is_continuous_in_the_window(x0, width):
    """A window moved or resized by 1e-7 px changes the crop by as little, also where
    OpenCV's integer-factor prefilter would switch factor or grid."""
    img = _noise()
    out = [
        apply_crop(img, CropTransform(x0 + dx, 40.0 + dx, width + dw, width + dw, 96, 96))
        for dx, dw in ((-1e-7, -1e-7), (1e-7, 1e-7))
    ]
    assert np.abs(out[1] - out[0]).max() < 1e-5


@settings(max_examples=40, deadline=None)
@given(
    x0=st.floats(-50.0, 400.0),
    y0=st.floats(-50.0, 250.0),
    width=st.floats(20.0, 600.0),
    dx=st.floats(-1e-3, 1e-3),
    dw=st.floats(-1e-3, 1e-3),
)
def test_output_is_lipschitz_in_the_window(x0, y0, width, dx, dw):
    """In [0, 1] images, moving each footprint edge by d source pixels changes an output
    pixel by at most d / footprint per edge and axis."""
    img = _noise(seed=1)
    a = apply_crop(img, CropTransform(x0, y0, width, width * 0.625, 64, 40))
    b = apply_crop(img, CropTransform(x0 + dx, y0 + dx, width + dw, (width + dw) * 0.625, 64, 40))
    assert np.abs(a - b).max() <= 4.0 * (abs(dx) + abs(dw)) + 1e-5


def test_uint8_is_rounded_and_outside_is_zero():
    img = np.full((50, 80), 201, np.uint8)
    out = apply_crop(img, CropTransform(-20.0, -10.5, 60.0, 60.0, 30, 30))
    assert out.dtype == np.uint8
    assert out[0, 0] == 0 and out[-1, -1] == 201
    assert out[5, 15] == 151  # footprint rows -1 to 1, image from -0.5: 3/4 of 201
