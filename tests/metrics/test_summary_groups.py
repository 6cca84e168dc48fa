"""Summaries per group of images: by background and by object size."""

from __future__ import annotations

import numpy as np
import pytest

from satpose.metrics import (
    SIZE_CLASSES,
    per_image_table,
    size_classes,
    summarize,
    summarize_groups,
)

Q = np.array([1.0, 0.0, 0.0, 0.0])


def _rows(box_est: np.ndarray, box_gt: np.ndarray) -> list[dict]:
    n = len(box_gt)
    q, r = np.tile(Q, (n, 1)), np.tile([0.0, 0.0, 10.0], (n, 1))
    return per_image_table([f"{i}.png" for i in range(n)], q, r + 0.1, q, r, box_est, box_gt)


def test_size_classes_by_the_larger_side_over_the_image_width():
    box = np.array([[0, 0, 95, 10], [0, 0, 10, 96], [0, 0, 200, 5], [0, 0, 500, 5]], float)
    assert size_classes(box, 960).tolist() == ["small", "medium", "large", "very large"]
    assert size_classes(box[:1], np.array([400.0])).tolist() == ["large"]  # 95 / 400
    assert size_classes(np.full((1, 4), np.nan), 960).tolist() == [""]
    assert [name for name, _ in SIZE_CLASSES][-1] == "very large"


def test_group_summaries_are_the_summaries_of_the_groups_rows():
    gt = np.array([[0, 0, 10, 10]] * 4, float)
    est = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [0, 0, 10, 10], [2, 2, 4, 4]], float)
    rows = _rows(est, gt)
    bg = ["black", "earth", "black", ""]  # the last: no background recorded
    out = summarize_groups(rows, {"background": bg, "size": size_classes(gt, 200)})
    assert set(out) == {"by_background", "by_size"}
    assert list(out["by_background"]) == ["black", "earth"]
    order = summarize_groups(rows, {"size": ["large", "small", "very large", "small"]})
    assert list(order["by_size"]) == ["small", "large", "very large"]
    black = out["by_background"]["black"]
    assert black == summarize([rows[0], rows[2]])
    assert out["by_background"]["earth"]["table2"]["mean_iou"] == pytest.approx(1 / 3)
    assert out["by_background"]["earth"]["share_iou_under_half"] == 1.0
    assert list(out["by_size"]) == ["small"] and out["by_size"]["small"]["n"] == 4
    assert summarize_groups(rows, {"background": [""] * 4}) == {"by_background": {}}


def test_group_table_text():
    from satpose.metrics import format_groups

    gt = np.array([[0, 0, 10, 10]] * 3, float)
    est = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [2, 2, 4, 4]], float)
    rows = _rows(est, gt)
    s = summarize(rows) | summarize_groups(
        rows, {"background": ["black", "earth", "earth"], "size": ["small"] * 3}
    )
    lines = format_groups(s).splitlines()
    assert lines[0].split()[:3] == ["Images", "n", "Mean"]
    cells = {line.split("  ")[0].strip(): line.split() for line in lines[2:]}
    assert set(cells) == {"background black", "background earth", "size small"}
    assert cells["background earth"][2:6] == ["2", "0.1867", "0.1867", "1.000"]
    assert format_groups(summarize(rows)) == ""


def test_the_evaluator_groups_by_the_labels_backgrounds_and_the_box_sizes():
    from satpose.data.labels import Label
    from satpose.evaluation.evaluator import group_summaries

    gt = np.array([[0, 0, 10, 10], [0, 0, 50, 10], [0, 0, 10, 10]], float)
    rows = _rows(gt, gt)
    labels = [Label(f"{i}.png", Q, np.zeros(3), extra={"background": b}) for i, b in
              enumerate(["earth", "black", "earth"])]  # fmt: skip
    out = group_summaries(rows, labels, gt, np.full(3, 100.0))
    assert {k: v["n"] for k, v in out["by_background"].items()} == {"earth": 2, "black": 1}
    assert {k: v["n"] for k, v in out["by_size"].items()} == {"medium": 2, "very large": 1}
    no_bg = [Label(f"{i}.png", Q, np.zeros(3)) for i in range(3)]  # e.g. real SPEED labels
    assert set(group_summaries(rows, no_bg, gt, np.full(3, 100.0))) == {"by_size"}
