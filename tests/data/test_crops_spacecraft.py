"""Crops cut from a dataset of another spacecraft: where a label has no box, the
window is about the box of that spacecraft's keypoints, not Tango's."""

from __future__ import annotations

import json

import numpy as np

from satpose.data.boxes import label_box_at
from satpose.data.crops import cut_shards, read_crops
from satpose.data.example import write_example_dataset
from satpose.data.layout import Dataset
from satpose.geometry import crop_window
from satpose.spacecraft import Spacecraft, builtin, write_spacecraft


def test_cut_crops_without_label_boxes_follow_the_spacecraft_s_keypoints(tmp_path) -> None:
    root = write_example_dataset(tmp_path / "ds", n_train=3, n_test=1, size=(320, 200))
    t = builtin("tango")
    top = Spacecraft("top", t.keypoints[:4], t.centre, t.span, t.bounding_radius)
    write_spacecraft(root, top)
    rows = json.loads((root / "train.json").read_text())
    for r in rows:  # no label boxes: the window comes from the keypoints
        r.pop("bbox", None)
        r["keypoints"], r["keypoints_visible"] = r["keypoints"][:4], r["keypoints_visible"][:4]
    (root / "train.json").write_text(json.dumps(rows))
    cut_shards(root, tmp_path / "crops", seed=5, crop=48)
    crops = read_crops(tmp_path / "crops")
    ds = Dataset.open(root)
    for j, lb in enumerate(ds.split("train").labels):
        rng = np.random.default_rng([5, j])
        box = label_box_at(lb, ds.camera, (320, 200), top.keypoints)
        assert not np.allclose(box, label_box_at(lb, ds.camera, (320, 200)))  # not Tango's
        cw = crop_window(box, (48, 48), scale=1.25, jitter=(0.1, 0.15), rng=rng)
        np.testing.assert_allclose(crops.crop[j], [cw.x0, cw.y0, cw.width, cw.height])
