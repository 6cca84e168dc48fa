"""A dataset's spacecraft: ``spacecraft.json`` at its root (Tango without one), never
taken for a split, and what the data layer derives from the keypoints (boxes, the
validator's checks of the label's keypoint extras) follows it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from satpose.data.boxes import label_box
from satpose.data.example import write_example_dataset
from satpose.data.layout import Dataset
from satpose.data.validate import validate_dataset
from satpose.spacecraft import Spacecraft, builtin, write_spacecraft


def _subset(n: int) -> Spacecraft:
    t = builtin("tango")
    return Spacecraft(f"tango{n}", t.keypoints[:n], t.centre, t.span, t.bounding_radius)


@pytest.fixture(scope="module")
def speed(tmp_path_factory) -> Path:
    return write_example_dataset(tmp_path_factory.mktemp("sc") / "speed", n_train=3, n_test=1)


def test_the_dataset_reads_its_spacecraft_and_tango_without_one(speed, tmp_path) -> None:
    assert Dataset.open(speed).spacecraft == builtin("tango")
    root = tmp_path / "six"
    write_example_dataset(root, n_train=3, n_test=1)
    write_spacecraft(root, _subset(6))
    ds = Dataset.open(root)
    assert ds.spacecraft.n_keypoints == 6 and ds.spacecraft.name == "tango6"
    assert "spacecraft" not in ds.split_names()
    # even where images/spacecraft/ would make a SPEED split of it
    (root / "images" / "spacecraft").mkdir()
    assert Dataset.open(root).split_names() == ["train", "test"]


def test_a_box_without_a_label_box_comes_from_the_spacecraft_s_keypoints(speed) -> None:
    ds = Dataset.open(speed)
    lb = ds.split("train").labels[0]
    lb.extra.pop("bbox", None)
    whole = label_box(lb, ds.camera)
    np.testing.assert_array_equal(whole, label_box(lb, ds.camera, builtin("tango").keypoints))
    top = label_box(lb, ds.camera, _subset(4).keypoints)  # the top face alone
    assert not np.allclose(top, whole)
    assert top[0] >= whole[0] and top[1] >= whole[1] and top[2] <= whole[2]


def test_validate_checks_label_keypoints_against_the_spacecraft_s_count(tmp_path) -> None:
    root = write_example_dataset(tmp_path / "ds", n_train=2, n_test=1)
    assert not validate_dataset(root, decode="none").problems
    write_spacecraft(root, _subset(6))
    problems = validate_dataset(root, decode="none").problems
    kinds = {p.kind for p in problems}
    assert kinds == {"keypoints"} and len(problems) == 2 * 2  # keypoints + visible, 2 labels
    assert any("keypoints must be 6 x [u, v] numbers" in p.reason for p in problems)
    rows = json.loads((root / "train.json").read_text())
    for r in rows:
        r["keypoints"], r["keypoints_visible"] = r["keypoints"][:6], r["keypoints_visible"][:6]
    (root / "train.json").write_text(json.dumps(rows))
    assert not validate_dataset(root, decode="none").problems
