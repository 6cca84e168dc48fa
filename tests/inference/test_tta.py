"""Test-time augmentation: mirrored detector inputs, quarter-turned pose crops."""

from __future__ import annotations

import numpy as np
import pytest

from satpose.inference.tta import detect_flipped, pose_rotated
from satpose.model.heatmaps import decode_heatmaps, gaussian_logits, softmax_maps


def _bright_box(x: np.ndarray) -> np.ndarray:
    """A detector that is exact under mirrors: the normalised box of pixels > 0.5,
    with confidence 0.9."""
    out = []
    for im in x[:, 0]:
        ys, xs = np.nonzero(im > 0.5)
        h, w = im.shape
        box = [xs.min() / w, ys.min() / h, (xs.max() + 1) / w, (ys.max() + 1) / h]
        out.append([*box, 0.9])
    return np.array(out)


def test_mirror_equivariant_detector_is_unchanged():
    x = np.zeros((2, 1, 40, 64), np.float32)
    x[0, 0, 5:17, 9:30] = 1.0
    x[1, 0, 20:38, 40:61] = 1.0
    np.testing.assert_allclose(detect_flipped(_bright_box, x), _bright_box(x), atol=1e-12)


def test_constant_detector_is_averaged_with_its_reflections():
    calls = []

    def constant(x):
        calls.append(len(x))
        return np.tile([0.1, 0.2, 0.5, 0.6, 0.8], (len(x), 1))

    out = detect_flipped(constant, np.zeros((3, 1, 8, 8), np.float32))
    assert calls == [9]  # one batch: the inputs and their two mirrors
    # x: (0.1 + (1 - 0.5) + 0.1) / 3; y: (0.2 + 0.2 + (1 - 0.6)) / 3
    want = [(0.1 + 0.5 + 0.1) / 3, (0.2 + 0.2 + 0.4) / 3, (0.5 + 0.9 + 0.5) / 3]
    want += [(0.6 + 0.6 + 0.8) / 3, 0.8]
    np.testing.assert_allclose(out, np.tile(want, (3, 1)), atol=1e-12)


def _spot_net(stride: int = 4, sigma: float = 3.0):
    """A pose "network" that is exact under turns: one heatmap about the brightest
    pixel, and a ``t`` that records the input's first row (to see which copy it is)."""

    def run(x):
        n, _, h, w = x.shape
        idx = x[:, 0].reshape(n, -1).argmax(1)
        uv = np.stack([idx % w, idx // w], -1)[:, None].astype(float)
        hm = gaussian_logits(uv, (h // stride, w // stride), stride, sigma)
        return {"heatmaps": hm.astype(np.float32), "t": x[:, 0, 0, :3].copy()}

    return run


@pytest.mark.parametrize("turns", [2, 4])
def test_turned_crops_keep_an_equivariant_keypoint(turns):
    x = np.zeros((2, 1, 32, 32), np.float32)
    x[0, 0, 9, 22] = 1.0
    x[1, 0, 25, 3] = 1.0
    x[1, 0, 0, :3] = [0.1, 0.2, 0.3]
    net = _spot_net()
    one, many = pose_rotated(net, x, 1), pose_rotated(net, x, turns)
    np.testing.assert_array_equal(many["t"], one["t"])  # from the unturned crops
    uv1, _ = decode_heatmaps(one["heatmaps"], 4)
    uvn, _ = decode_heatmaps(many["heatmaps"], 4)
    np.testing.assert_allclose(uvn, uv1, atol=1e-6)
    np.testing.assert_allclose(uvn[:, 0], [[22, 9], [3, 25]], atol=0.6)


def test_turned_heatmaps_average_as_probabilities():
    def corner(x):  # every copy puts its keypoint in its own top-left cell
        hm = np.full((len(x), 1, 4, 4), -50.0, np.float32)
        hm[:, :, 0, 0] = 0.0
        return {"heatmaps": hm}

    p = softmax_maps(pose_rotated(corner, np.zeros((1, 1, 16, 16), np.float32), 4)["heatmaps"])
    # the four copies' top-left cells are the four corners of the unturned crop
    corners = p[0, 0, [0, 0, -1, -1], [0, -1, 0, -1]]
    np.testing.assert_allclose(corners, 0.25, atol=1e-6)
    # the copies disagree: peaks at the four corners of a 4-cell map, each 1.5 cells
    # from their mean along both axes
    spread = pose_rotated(corner, np.zeros((1, 1, 16, 16), np.float32), 4)["keypoint_spread"]
    np.testing.assert_allclose(spread, [[np.sqrt(2 * 1.5**2) / 4]], rtol=1e-6)


@pytest.mark.parametrize("turns", [2, 4])
def test_copies_that_agree_have_no_spread(turns):
    x = np.zeros((1, 1, 32, 32), np.float32)
    x[0, 0, 9, 22] = 1.0
    out = pose_rotated(_spot_net(), x, turns)
    np.testing.assert_array_equal(out["keypoint_spread"], [[0.0]])
    assert "keypoint_spread" not in pose_rotated(_spot_net(), x, 1)  # no turns, no evidence


def test_peak_spread_by_hand():
    from satpose.inference.tta import peak_spread

    probs = np.zeros((2, 1, 2, 4, 8))
    probs[0, 0, 0, 3, 2] = probs[1, 0, 0, 3, 4] = 1.0  # x 2 and 4: 1 cell from x 3
    probs[:, 0, 1, 1, 5] = 1.0  # both copies alike
    np.testing.assert_allclose(peak_spread(probs), [[1 / 8, 0.0]])


def test_quarter_turns_need_square_crops():
    with pytest.raises(ValueError, match="square"):
        pose_rotated(_spot_net(), np.zeros((1, 1, 32, 48), np.float32), 4)
    with pytest.raises(ValueError, match="1, 2 or 4"):
        pose_rotated(_spot_net(), np.zeros((1, 1, 32, 32), np.float32), 3)


def test_config_refuses_quarter_turns_of_an_oblong_crop():
    from pydantic import ValidationError

    from satpose.model.config import PoseNetConfig

    kp = {"tta_turns": 4}
    with pytest.raises(ValidationError, match="square"):
        PoseNetConfig(input_size=(96, 128), heads=("keypoints",), keypoints=kp)
    assert PoseNetConfig(input_size=(96, 128), keypoints={"tta_turns": 2}).keypoints.tta_turns == 2


def test_settings_with_tta_on_off_and_unchanged():
    from satpose.inference.pipeline import PipelineSettings

    square = PipelineSettings((80, 128), (48, 48), 1.25)
    oblong = PipelineSettings((80, 128), (48, 64), 1.25, detector_flips=True, pose_turns=2)
    assert square.with_tta(None) is square
    on = square.with_tta(True)
    assert on.detector_flips and on.pose_turns == 4 and on.crop_scale == 1.25
    assert oblong.with_tta(True).pose_turns == 2  # quarter-turns need a square crop
    off = oblong.with_tta(False)
    assert not off.detector_flips and off.pose_turns == 1
