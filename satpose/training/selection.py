"""Which validation keeps a fine-tune's weights.

A fine-tune starts from weights that were trained long (a shipped model): a short run
on a few thousand images often moves its validation mean by less than the noise of
those images, and a gain that small does not carry over to new images. So a fine-tune
replaces its starting weights only where the validation images show a real gain: a
one-sided paired t-test of the per-image values against the starting weights' on the
same images (SciPy's :func:`~scipy.stats.ttest_rel`), at ``runtime.fine_tune_p``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats


def paired_gain_p(new: Sequence[float], start: Sequence[float], *, higher_is_better: bool) -> float:
    """One-sided p-value of "``new`` is better than ``start``" over paired per-image
    values (pairs with a non-finite value left out). Where every difference is the
    same (up to rounding), 0.0 for a gain and 1.0 otherwise; 1.0 without pairs."""
    a, b = np.asarray(new, dtype=float), np.asarray(start, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired_gain_p: {a.shape} values against {b.shape}")
    ok = np.isfinite(a) & np.isfinite(b)
    d = a[ok] - b[ok] if higher_is_better else b[ok] - a[ok]
    if d.size == 0:
        return 1.0
    if np.ptp(d) <= 1e-9 * max(1.0, float(np.abs(d).max())):
        return 0.0 if d.mean() > 0 else 1.0  # no spread (up to rounding): no t statistic
    return float(stats.ttest_rel(d, np.zeros_like(d), alternative="greater").pvalue)


def replaces_start(
    new: Sequence[float],
    start: Sequence[float] | None,
    *,
    higher_is_better: bool,
    p_max: float,
) -> tuple[bool, float]:
    """Whether validation values ``new`` may replace the starting weights (their values
    ``start``; None: not a fine-tune, or its start had no finite measure: always), and
    the p-value (NaN without a start). ``p_max`` 1.0 accepts any gain of the mean
    (every p-value is at most 1)."""
    if start is None:
        return True, float("nan")
    p = paired_gain_p(new, start, higher_is_better=higher_is_better)
    return p <= p_max, p


def fine_tune_verdict(
    rows: Sequence[dict[str, Any]],
    start_values: dict[str, list[float]] | None,
    column: str,
    p_max: float,
    epoch: int,
) -> tuple[bool, str]:
    """Whether a validation (its per-image ``rows``), which beats the kept weights'
    mean in ``column`` ("iou": higher is better, "score_speed": lower), may replace
    them: always, except in a fine-tune (``start_values``: its starting weights'
    values), whose starting weights go only for a gain beyond the noise of the
    validation images. Returns the verdict and a line to show ("" for none)."""
    start = (start_values or {}).get(column)
    if start is not None and len(start) != len(rows):  # the split changed on a resume
        return True, "the validation images are not the fine-tune start's: no paired test"
    higher = column == "iou"
    values = [float(r[column]) for r in rows]
    ok, p = replaces_start(values, start, higher_is_better=higher, p_max=p_max)
    if ok:
        return True, ""
    what = "mean IoU" if higher else "SPEED score"
    return False, (
        f"epoch {epoch + 1}'s validation {what} gains on the starting weights' by less "
        f"than the noise of its {len(rows)} images (one-sided paired t-test p = {p:.3f} "
        f"> runtime.fine_tune_p = {p_max:g}): the kept weights stay"
    )
