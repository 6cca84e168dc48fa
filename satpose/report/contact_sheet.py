"""A contact sheet: a grid of a dataset's images, for looking at renders by eye."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def contact_sheet(
    root: Path, split: str | None = None, *, n: int = 12, cols: int = 4, width: int = 320
) -> np.ndarray:
    """The first ``n`` images of ``split`` (default: the first split) of the dataset at
    ``root``, resized to ``width`` pixels wide and tiled ``cols`` to a row (8-bit)."""
    import cv2

    from satpose.data.layout import Dataset

    ds = Dataset.open(root)
    s = ds.split(split or ds.split_names()[0])
    tiles = []
    for lb in s.labels[:n]:
        img = cv2.imread(str(s.image_path(lb)), cv2.IMREAD_GRAYSCALE)
        h = round(img.shape[0] * width / img.shape[1])
        tiles.append(cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA))
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)]
    sheet = np.vstack(rows)
    # thin grid lines between tiles
    th, tw = tiles[0].shape
    sheet[::th, :] = 90
    sheet[:, ::tw] = 90
    return sheet


__all__ = ["contact_sheet"]
