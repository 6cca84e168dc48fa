"""Boxes of the spacecraft: from a mask, from a label, in an image's pixels.

Boxes are ``(x_min, y_min, x_max, y_max)`` in continuous pixel coordinates with
pixel centres at integer coordinates, so pixel ``(u, v)`` covers
``[u - 0.5, u + 0.5] x [v - 0.5, v + 0.5]`` and the image ``W x H`` spans
``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` (what ``satpose validate`` accepts, and what
:func:`satpose.metrics.bbox_iou`'s areas measure).
"""

from __future__ import annotations

import numpy as np

from satpose.data.labels import Label
from satpose.errors import SatposeError
from satpose.geometry import Camera, bbox_of_points, project_points
from satpose.tango import KEYPOINTS


def mask_bbox(mask: np.ndarray) -> list[float] | None:
    """Box enclosing a boolean mask's pixels: their outer edges, pixel centres +- 0.5
    (a one-pixel mask has a box of area 1); None for an empty mask.

    A plain list, as stored in a label's ``bbox`` (rendered datasets have always
    written this convention)."""
    rows = np.flatnonzero(np.any(mask, axis=1))
    cols = np.flatnonzero(np.any(mask, axis=0))
    if rows.size == 0:
        return None
    return [
        float(cols[0]) - 0.5,
        float(rows[0]) - 0.5,
        float(cols[-1]) + 0.5,
        float(rows[-1]) + 0.5,
    ]


def label_box(label: Label, camera: Camera, keypoints: np.ndarray | None = None) -> np.ndarray:
    """The label's true box in pixels of the dataset image: ``extra["bbox"]`` if
    present, else the box of the projected spacecraft ``keypoints`` (K, 3) (default
    Tango's), clipped to the range of pixel centres."""
    if "bbox" in label.extra:
        return np.asarray(label.extra["bbox"], dtype=np.float64).reshape(4)
    if not label.has_pose:
        raise SatposeError(f"{label.filename}: no bbox and no pose to derive one from")
    kp = KEYPOINTS if keypoints is None else keypoints
    uv = project_points(kp, label.q, label.r, camera)
    b = bbox_of_points(uv)
    lim = np.array([camera.width - 1, camera.height - 1] * 2, dtype=np.float64)
    return np.clip(b, 0.0, lim)


def label_box_at(
    label: Label, camera: Camera, size: tuple[int, int], keypoints: np.ndarray | None = None
) -> np.ndarray:
    """:func:`label_box` in pixels of an image of ``size = (width, height)``: scaled
    by the width and height ratios, as :meth:`Camera.scaled` scales the camera."""
    box = label_box(label, camera, keypoints)
    if camera.size == tuple(size):
        return box
    sx, sy = size[0] / camera.width, size[1] / camera.height
    return box * np.array([sx, sy, sx, sy])


__all__ = ["label_box", "label_box_at", "mask_bbox"]
