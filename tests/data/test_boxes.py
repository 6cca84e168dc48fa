"""Boxes (mask_bbox, label_box, label_box_at) and image files (list_images, read_gray)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.data.boxes import label_box, label_box_at, mask_bbox
from satpose.data.images import IMAGE_SUFFIXES, is_image_file, list_images, read_gray
from satpose.data.labels import Label
from satpose.errors import SatposeError
from satpose.geometry import Camera, bbox_of_points, project_points
from satpose.metrics import bbox_iou
from satpose.tango import KEYPOINTS


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_mask_bbox_is_the_outer_edges_of_the_mask_pixels(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random((int(rng.integers(1, 25)), int(rng.integers(1, 25)))) < 0.1
    box = mask_bbox(mask)
    if not mask.any():
        assert box is None
        return
    rows, cols = np.nonzero(mask)
    assert box == [cols.min() - 0.5, rows.min() - 0.5, cols.max() + 0.5, rows.max() + 0.5]
    assert all(type(v) is float for v in box)  # JSON-ready, as stored in labels


def test_mask_bbox_area_counts_pixels() -> None:
    mask = np.zeros((10, 12), bool)
    mask[3, 4] = True
    box = np.asarray(mask_bbox(mask))
    assert (box[2] - box[0]) * (box[3] - box[1]) == 1.0
    mask[3:6, 4:8] = True  # a 3 x 4 block: area 12, IoU with its own pixel 1/12
    block = np.asarray(mask_bbox(mask))
    assert (block[2] - block[0]) * (block[3] - block[1]) == 12.0
    assert float(bbox_iou(box, block)) == pytest.approx(1 / 12)
    full = mask_bbox(np.ones((7, 9), bool))
    assert full == [-0.5, -0.5, 8.5, 6.5]  # the image's own extent


def _pose_label(extra: dict | None = None) -> Label:
    q = np.array([0.8, 0.2, -0.4, 0.4])
    return Label("img000001.jpg", q / np.linalg.norm(q), np.array([0.1, -0.2, 9.0]), extra or {})


def test_label_box_prefers_the_stored_bbox_then_keypoints() -> None:
    cam = Camera.speed()
    stored = _pose_label({"bbox": [10.5, 20.5, 300.5, 400.5]})
    np.testing.assert_array_equal(label_box(stored, cam), [10.5, 20.5, 300.5, 400.5])
    lb = _pose_label()
    want = bbox_of_points(project_points(KEYPOINTS, lb.q, lb.r, cam))
    np.testing.assert_allclose(label_box(lb, cam), want)
    far_left = Label(lb.filename, lb.q, np.array([-2.0, 0.0, 5.0]), {})
    b = label_box(far_left, cam)
    assert b[0] == 0.0 and 0.0 <= b[2] <= cam.width - 1
    with pytest.raises(SatposeError, match="img000002.jpg: no bbox"):
        label_box(Label("img000002.jpg", None, None, {}), cam)


def test_label_box_at_scales_with_the_image() -> None:
    cam = Camera.speed()
    lb = _pose_label({"bbox": [100.0, 60.0, 500.0, 300.0]})
    np.testing.assert_array_equal(label_box_at(lb, cam, cam.size), [100, 60, 500, 300])
    half = label_box_at(lb, cam, (960, 400))
    np.testing.assert_allclose(half, [50.0, 20.0, 250.0, 100.0])


def test_list_images_and_read_gray(tmp_path) -> None:
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    for name in ("b.PNG", "a.png", "c.tif"):
        cv2.imwrite(str(tmp_path / name), img)
    (tmp_path / "notes.txt").write_text("x")
    found = list_images([tmp_path])
    assert [p.name for p in found] == ["a.png", "b.PNG", "c.tif"]
    assert list_images([tmp_path / "notes.txt"]) == [tmp_path / "notes.txt"]  # files as given
    np.testing.assert_array_equal(read_gray(found[0]), img)
    with pytest.raises(SatposeError, match="notes.txt: cannot read image"):
        read_gray(tmp_path / "notes.txt")
    assert all(is_image_file(tmp_path / f"x{s.upper()}") for s in IMAGE_SUFFIXES)
    assert not is_image_file(tmp_path / "x.json")
