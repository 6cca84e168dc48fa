"""Heatmap targets and decoding: the round trip lands on the keypoint, confidences
tell sharp from split maps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.model.heatmaps import cell_centres, decode_heatmaps, gaussian_logits, softmax_maps


def test_cell_centres_follow_the_pixel_centre_convention() -> None:
    # stride 4: cell 0 covers input pixels 0..3, whose centres average to 1.5
    assert np.allclose(cell_centres(3, 4), [1.5, 5.5, 9.5])
    assert np.allclose(cell_centres(2, 1), [0.0, 1.0])


@settings(max_examples=60, deadline=None)
@given(
    u=st.floats(4.0, 120.0),
    v=st.floats(4.0, 120.0),
    sigma=st.floats(2.0, 8.0),
    stride=st.sampled_from([2, 4, 8]),
)
def test_round_trip_is_exact_for_gaussian_maps(u, v, sigma, stride) -> None:
    shape = (128 // stride, 128 // stride)
    logits = gaussian_logits(np.array([[u, v]]), shape, stride, sigma)
    assert np.allclose(softmax_maps(logits).sum(axis=(-1, -2)), 1.0)
    uv, conf = decode_heatmaps(logits, stride)
    assert np.abs(uv[0] - [u, v]).max() < 0.1
    assert 0.0 < conf[0] <= 1.0 + 1e-12


def test_batch_shapes_and_split_maps_have_low_confidence() -> None:
    rng = np.random.default_rng(0)
    uv = rng.uniform(10, 118, (3, 11, 2))
    logits = gaussian_logits(uv, (32, 32), 4, 4.0)
    out, conf = decode_heatmaps(logits, 4)
    assert out.shape == (3, 11, 2) and conf.shape == (3, 11)
    assert np.abs(out - uv).max() < 0.1 and conf.min() > 0.9
    # two equal peaks far apart: half the mass near either, confidence about 0.5
    two = np.logaddexp(
        gaussian_logits(np.array([[20.0, 20.0]]), (32, 32), 4, 4.0),
        gaussian_logits(np.array([[100.0, 100.0]]), (32, 32), 4, 4.0),
    )
    _, c2 = decode_heatmaps(two, 4)
    assert 0.4 < c2[0] < 0.6


def test_flat_and_edge_maps_stay_finite() -> None:
    flat = np.zeros((1, 16, 16))
    uv, conf = decode_heatmaps(flat, 4)
    assert np.isfinite(uv).all() and conf[0] < 0.2
    corner = gaussian_logits(np.array([[-3.0, -3.0]]), (16, 16), 4, 3.0)
    uv, _ = decode_heatmaps(corner, 4)
    assert np.isfinite(uv).all() and uv[0, 0] <= 1.5 and uv[0, 1] <= 1.5
