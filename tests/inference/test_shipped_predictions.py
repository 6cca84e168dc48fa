"""The shipped model predicts as it did before the spacecraft travelled with models:
``tango-quick`` (a folder without ``spacecraft.json``) is Tango, and its poses,
keypoints on three example images are those it gave then, and its confidences those
of the calibration it ships with."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

# tango-quick on write_example_dataset(layout="speed", n_train=1, n_test=3, size=(480, 300))
Q = [
    [0.503277752, 0.718067837, 0.155108712, 0.455007003],
    [-0.435986497, 0.756236039, -0.393945139, -0.28780211],
    [0.658059876, -0.471397455, 0.497761475, -0.311408339],
]
R = [
    [-0.003170423, 0.049652968, 3.792038495],
    [-0.01274076, -0.034744574, 4.816520885],
    [0.31694997, -0.527349762, 6.951543547],
]
METHODS = ["transformer", "transformer", "fused"]
KEYPOINTS_3 = [  # the first three keypoints of each image (px)
    [[313.318904, 208.889609], [309.505948, 207.283722], [309.573911, 204.755796]],
    [[246.991587, 238.183369], [228.860536, 96.645478], [227.031021, 96.486172]],
    [[317.606161, 57.575522], [295.099764, 153.597928], [314.217886, 88.255911]],
]
# 1 - p_wrong of the calibration shipped with it (16 kinds of evidence): all three are
# flagged, the two fallbacks and the one PnP pose (these tiny renders are far off)
CONFIDENCE = [0.007563253, 0.002834853, 0.361069075]


def test_tango_quick_predicts_as_before(tmp_path) -> None:
    from satpose.data.example import write_example_dataset
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.inference.load import load_pipeline
    from satpose.spacecraft import builtin

    root = write_example_dataset(tmp_path / "ex", layout="speed", n_train=1, n_test=3)
    ds = Dataset.open(root)
    sp = ds.split("test")
    imgs = [read_gray(sp.image_path(lb)) for lb in sp.labels]
    loaded = load_pipeline("tango-quick")
    assert loaded.settings.spacecraft == builtin("tango")
    assert loaded.config.model.pose.keypoints.n_keypoints == 11
    res = loaded.pipeline.infer(imgs, ds.camera)
    np.testing.assert_allclose(res["q"], Q, atol=1e-6)
    np.testing.assert_allclose(res["r"], R, atol=1e-6)
    assert list(res["method"]) == METHODS
    assert res["keypoints"].shape == (3, 11, 2)
    np.testing.assert_allclose(res["keypoints"][:, :3], KEYPOINTS_3, atol=1e-4)
    np.testing.assert_allclose(res["confidence"], CONFIDENCE, atol=1e-6)
    assert res["flagged"].all()
