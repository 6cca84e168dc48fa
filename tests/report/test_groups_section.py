"""The report's section of IoU by background and by object size."""

from __future__ import annotations

import numpy as np

from satpose.metrics import per_image_table, summarize, summarize_groups
from satpose.report.sections import groups_section


def test_groups_section_rows_and_none_without_groups():
    n = 4
    q, r = np.tile([1.0, 0, 0, 0], (n, 1)), np.tile([0.0, 0.0, 10.0], (n, 1))
    gt = np.array([[0, 0, 10, 10]] * n, float)
    est = gt + np.array([[0, 0, 0, 0], [5, 0, 5, 0], [0, 0, 0, 0], [1, 1, 1, 1]])
    rows = per_image_table([f"{i}.png" for i in range(n)], q, r, q, r, est, gt)
    metrics = summarize(rows)
    assert groups_section(metrics) is None  # metrics.json of runs evaluated before
    metrics |= summarize_groups(rows, {"background": ["black", "earth"] * 2})
    sec = groups_section(metrics)
    headers, cells = sec.table
    assert headers[:3] == ("Images", "n", "Mean IoU")
    assert [c[0] for c in cells] == ["background black", "background earth"]
    black = summarize([rows[0], rows[2]])["table2"]["mean_iou"]
    assert cells[0][1:3] == ("2", f"{black:.4f}") and "small under 0.1" in sec.text
