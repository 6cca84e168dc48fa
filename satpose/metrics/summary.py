"""The summary of a per-image table (the ``metrics.json`` layout of
``docs/architecture.md``): Table II statistics, the SPEED and SPEED+ scores, and the
same per group of rows (:func:`summarize_by`, :func:`summarize_groups`: by background,
by object size)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from satpose.metrics.per_image import PerImage

#: A per-image table in any of the forms :meth:`PerImage.of` takes.
Table = PerImage | Sequence[Mapping[str, Any]] | Mapping[str, Any]


def _stat(fn: Callable[[np.ndarray], Any], x: np.ndarray, *, skip_nan: bool) -> float | None:
    """Mean / median, or None (JSON null) when it has no value: with ``skip_nan`` when
    no value is finite, otherwise when any value is not."""
    finite = np.isfinite(x)
    if skip_nan:
        x = x[finite]
    elif not finite.all():
        return None
    return float(fn(x)) if x.size else None


def summarize(per_image: Table, *, split: str = "", dataset: str = "") -> dict[str, Any]:
    """Summary in the ``metrics.json`` layout: Table II (mean / median IoU, rotation
    error in degrees, translation error in metres), the SPEED and SPEED+ scores,
    the mean / median relative translation error and the share of attitudes more
    than 90 degrees off (flips).

    ``per_image`` is a list of rows (:func:`~satpose.metrics.per_image_table`,
    :func:`~satpose.metrics.read_per_image_csv`), a mapping of column name to array
    or a :class:`PerImage`. IoU statistics skip NaN (images without a ground-truth
    box) and are None without any box. Pose statistics and scores never skip: one
    non-finite pose (a diverged network) makes them None, so a broken model can
    never look better than a working one.
    """
    t = PerImage.of(per_image)
    if len(t) == 0:
        raise ValueError("summarize: no images")

    def pose(fn: Callable[[np.ndarray], Any], column: str) -> float | None:
        return _stat(fn, t[column], skip_nan=False)

    return {
        "n": len(t),
        "table2": {
            "mean_iou": _stat(np.mean, t["iou"], skip_nan=True),
            "median_iou": _stat(np.median, t["iou"], skip_nan=True),
            "mean_rot_deg": pose(np.mean, "e_rot_deg"),
            "median_rot_deg": pose(np.median, "e_rot_deg"),
            "mean_t_m": pose(np.mean, "e_t_m"),
            "median_t_m": pose(np.median, "e_t_m"),
        },
        "speed_score": pose(np.mean, "score_speed"),
        "speedplus_score": pose(np.mean, "score_speedplus"),
        "mean_t_rel": pose(np.mean, "e_t_rel"),
        "median_t_rel": pose(np.median, "e_t_rel"),
        # attitude more than 90 deg off: a flip (e.g. the Tango body's near half-turn
        # symmetry about its z axis), the share of images
        "share_rot_over_90": pose(lambda e: np.mean(e > 90.0), "e_rot_deg"),
        # boxes with IoU under 0.5 (missed or far off), the share of images with a box
        "share_iou_under_half": _stat(lambda x: np.mean(x < 0.5), t["iou"], skip_nan=True),
        "split": split,
        "dataset": dataset,
    }


def summarize_by(
    per_image: Table, column: str, *, split: str = "", dataset: str = ""
) -> dict[Any, dict[str, Any]]:
    """:func:`summarize` of each group of rows that share a value of ``column`` (e.g. a
    background class), keyed by that value in order of first appearance. Rows whose
    value is NaN belong to no group."""
    t = PerImage.of(per_image)
    values = t[column]
    groups = [v for v in dict.fromkeys(values.tolist()) if v == v]  # v != v: NaN
    return {v: summarize(t.select(values == v), split=split, dataset=dataset) for v in groups}


#: Object size classes: the true box's larger side as a fraction of the image's width
#: (upper bounds, the last open); e.g. under 96, 96-192, 192-384, over 384 px at 960 px.
SIZE_CLASSES: tuple[tuple[str, float], ...] = (
    ("small", 0.1),
    ("medium", 0.2),
    ("large", 0.4),
    ("very large", np.inf),
)


def size_classes(box_gt: np.ndarray, image_width: np.ndarray | float) -> np.ndarray:
    """The :data:`SIZE_CLASSES` name of each true box ``(N, 4)`` (``""`` without a
    box), its larger side divided by its image's width."""
    b = np.asarray(box_gt, dtype=np.float64).reshape(-1, 4)
    side = np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) / np.asarray(image_width, float)
    names = np.array([name for name, _ in SIZE_CLASSES])
    idx = np.searchsorted([hi for _, hi in SIZE_CLASSES], side, side="right")
    return np.where(np.isfinite(side), names[np.minimum(idx, len(names) - 1)], "")


def summarize_groups(
    per_image: Table, groups: Mapping[str, Sequence[str]], **kw: str
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{"by_<name>": {value: summary}}`` for each grouping of ``groups`` (a name and
    one text value per row, e.g. ``{"background": ["black", "earth", ...]}``); rows
    whose value is empty belong to no group; groups in the order of
    :data:`SIZE_CLASSES`, other values sorted. ``kw``: ``split`` and ``dataset``."""
    t = PerImage.of(per_image)
    sizes = [name for name, _ in SIZE_CLASSES]
    out = {}
    for name, values in groups.items():
        v = np.asarray(values, dtype=str)
        keep = v != ""
        sub = PerImage({**t.select(keep).columns, name: v[keep]})
        by = summarize_by(sub, name, **kw) if len(sub) else {}
        # size classes from small to large, any other values alphabetically
        rank = {k: (sizes.index(k) if k in sizes else len(sizes), k) for k in by}
        out[f"by_{name}"] = {k: by[k] for k in sorted(by, key=rank.__getitem__)}
    return out
