"""Per-image tables (``per_image.csv``) and their summary (``metrics.json``, Table II).

The layouts are the shared contracts of ``docs/architecture.md``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import atomic_path
from satpose.metrics.pose_error import (
    bbox_iou,
    relative_translation_error,
    rotation_error_deg,
    speed_scores_per_image,
    translation_error_m,
)

#: Columns of ``per_image.csv``, in order.
PER_IMAGE_COLUMNS: tuple[str, ...] = (
    "filename",
    "qw_gt", "qx_gt", "qy_gt", "qz_gt",
    "rx_gt", "ry_gt", "rz_gt",
    "qw_est", "qx_est", "qy_est", "qz_est",
    "rx_est", "ry_est", "rz_est",
    "box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1",
    "box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1",
    "iou", "e_rot_deg", "e_t_m", "e_t_rel",
    "score_speed", "score_speedplus", "distance_m",
)  # fmt: skip

#: Table II columns: (key in ``summary["table2"]``, header, decimals).
TABLE2_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("mean_iou", "Mean IoU", 4),
    ("median_iou", "Median IoU", 4),
    ("mean_rot_deg", "Mean e_R (deg)", 4),
    ("median_rot_deg", "Median e_R (deg)", 4),
    ("mean_t_m", "Mean e_T (m)", 4),
    ("median_t_m", "Median e_T (m)", 4),
)


def _table2_row(*values: float | None) -> dict[str, float | None]:
    return dict(zip((k for k, _, _ in TABLE2_COLUMNS), values, strict=True))


#: The paper's Table II rows, for side-by-side reports (None: not reported).
PAPER_TABLE2: dict[str, dict[str, float | None]] = {
    "SPN": _table2_row(0.8582, 0.8908, 8.4254, 7.0689, 0.2937, 0.1803),
    "HRNet+PE": _table2_row(0.9534, 0.9634, 0.7277, 0.5214, 0.0359, 0.0147),
    "URSONet": _table2_row(None, None, 3.1036, 2.6205, 2.1890, 1.2718),
    "Proposed (paper)": _table2_row(0.9610, 0.9727, 0.6812, 0.5027, 0.0320, 0.0144),
}

_BOX_GT = ("box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1")
_BOX_EST = ("box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1")


def per_image_table(
    filenames: Sequence[str],
    q_est: np.ndarray,
    r_est: np.ndarray,
    q_gt: np.ndarray,
    r_gt: np.ndarray,
    box_est: np.ndarray | None = None,
    box_gt: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Rows of ``per_image.csv`` (one dict per image, keys :data:`PER_IMAGE_COLUMNS`).

    Arrays are batch-first (q ``(N, 4)``, r ``(N, 3)``, boxes ``(N, 4)``). Without
    ground-truth boxes the box columns and ``iou`` are NaN; a NaN estimated box
    against a real one is a missed detection and scores IoU 0.
    """
    n = len(filenames)
    q_est, q_gt = (np.asarray(x, dtype=np.float64).reshape(n, 4) for x in (q_est, q_gt))
    r_est, r_gt = (np.asarray(x, dtype=np.float64).reshape(n, 3) for x in (r_est, r_gt))
    nan_boxes = np.full((n, 4), np.nan)
    b_est = nan_boxes if box_est is None else np.asarray(box_est, np.float64).reshape(n, 4)
    b_gt = nan_boxes if box_gt is None else np.asarray(box_gt, np.float64).reshape(n, 4)
    missed = np.isnan(b_est).any(axis=1) & np.isfinite(b_gt).all(axis=1)
    cols: dict[str, np.ndarray] = {
        "iou": np.where(missed, 0.0, np.asarray(bbox_iou(b_est, b_gt)).reshape(n)),
        "e_rot_deg": np.asarray(rotation_error_deg(q_est, q_gt)).reshape(n),
        "e_t_m": np.asarray(translation_error_m(r_est, r_gt)).reshape(n),
        "e_t_rel": np.asarray(relative_translation_error(r_est, r_gt)).reshape(n),
        "score_speed": np.asarray(speed_scores_per_image(q_est, r_est, q_gt, r_gt)).reshape(n),
        "score_speedplus": np.asarray(
            speed_scores_per_image(q_est, r_est, q_gt, r_gt, apply_thresholds=True)
        ).reshape(n),
        "distance_m": np.linalg.norm(r_gt, axis=-1),
    }
    blocks = (
        (("qw_gt", "qx_gt", "qy_gt", "qz_gt"), q_gt),
        (("rx_gt", "ry_gt", "rz_gt"), r_gt),
        (("qw_est", "qx_est", "qy_est", "qz_est"), q_est),
        (("rx_est", "ry_est", "rz_est"), r_est),
        (_BOX_GT, b_gt),
        (_BOX_EST, b_est),
    )
    for names, arr in blocks:
        for j, name in enumerate(names):
            cols[name] = arr[:, j]
    names = PER_IMAGE_COLUMNS[1:]
    values = zip(*(np.asarray(cols[c], dtype=np.float64).tolist() for c in names), strict=True)
    return [
        {"filename": str(fname), **dict(zip(names, vals, strict=True))}
        for fname, vals in zip(filenames, values, strict=True)
    ]


def _fmt(x: Any) -> str:
    x = float(x)
    return "" if math.isnan(x) else repr(x)  # repr: shortest text that reads back exactly


def write_per_image_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write ``per_image.csv`` atomically (temp file in the same folder, then rename).

    NaN is written as an empty field; floats round-trip exactly.
    """
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(PER_IMAGE_COLUMNS)
        for row in rows:
            w.writerow([row["filename"], *(_fmt(row[c]) for c in PER_IMAGE_COLUMNS[1:])])


def read_per_image_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read ``per_image.csv`` back into rows (floats; empty fields are NaN)."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in PER_IMAGE_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise SatposeError(f"{path}: not a per-image table (missing {', '.join(missing)})")
            rows = []
            for line, rec in enumerate(reader, start=2):
                try:
                    row: dict[str, Any] = {"filename": rec["filename"]}
                    for c in PER_IMAGE_COLUMNS[1:]:
                        v = rec[c]
                        row[c] = float(v) if v not in ("", None) else math.nan
                except (TypeError, ValueError) as e:
                    raise SatposeError(f"{path}: line {line}: bad number ({e})") from e
                rows.append(row)
    except OSError as e:
        raise SatposeError(f"{path}: cannot read per-image table ({e.strerror or e})") from e
    return rows


def _column(per_image: Sequence[Mapping[str, Any]] | Mapping[str, Any], name: str) -> np.ndarray:
    if isinstance(per_image, Mapping):
        return np.asarray(per_image[name], dtype=np.float64).ravel()
    return np.array([row[name] for row in per_image], dtype=np.float64)


def _stat(fn, x: np.ndarray, *, skip_nan: bool) -> float | None:
    """Mean / median, or None (JSON null) when it has no value: with ``skip_nan`` when
    no value is finite, otherwise when any value is not."""
    finite = np.isfinite(x)
    if skip_nan:
        x = x[finite]
    elif not finite.all():
        return None
    return float(fn(x)) if x.size else None


def summarize(
    per_image: Sequence[Mapping[str, Any]] | Mapping[str, Any],
    *,
    split: str = "",
    dataset: str = "",
) -> dict[str, Any]:
    """Summary in the ``metrics.json`` layout: Table II (mean / median IoU, rotation
    error in degrees, translation error in metres), the SPEED and SPEED+ scores and
    the mean / median relative translation error.

    ``per_image`` is a list of rows (:func:`per_image_table`,
    :func:`read_per_image_csv`) or a mapping of column name to array. IoU statistics
    skip NaN (images without a ground-truth box) and are None without any box. Pose
    statistics and scores never skip: one non-finite pose (a diverged network) makes
    them None, so a broken model can never look better than a working one.
    """
    n = len(_column(per_image, "e_rot_deg"))
    if n == 0:
        raise ValueError("summarize: no images")
    iou = _column(per_image, "iou")
    rot = _column(per_image, "e_rot_deg")
    t = _column(per_image, "e_t_m")
    t_rel = _column(per_image, "e_t_rel")
    return {
        "n": n,
        "table2": {
            "mean_iou": _stat(np.mean, iou, skip_nan=True),
            "median_iou": _stat(np.median, iou, skip_nan=True),
            "mean_rot_deg": _stat(np.mean, rot, skip_nan=False),
            "median_rot_deg": _stat(np.median, rot, skip_nan=False),
            "mean_t_m": _stat(np.mean, t, skip_nan=False),
            "median_t_m": _stat(np.median, t, skip_nan=False),
        },
        "speed_score": _stat(np.mean, _column(per_image, "score_speed"), skip_nan=False),
        "speedplus_score": _stat(np.mean, _column(per_image, "score_speedplus"), skip_nan=False),
        "mean_t_rel": _stat(np.mean, t_rel, skip_nan=False),
        "median_t_rel": _stat(np.median, t_rel, skip_nan=False),
        "split": split,
        "dataset": dataset,
    }


def format_table2(
    summary: Mapping[str, Any],
    *,
    method: str = "satpose",
    compare: Mapping[str, Mapping[str, float | None]] | None = None,
) -> str:
    """Plain-text table laid out like the paper's Table II, then the scores.

    ``compare`` adds rows above ours (e.g. :data:`PAPER_TABLE2`); missing values
    print as ``-``.
    """
    rows = [(name, vals) for name, vals in (compare or {}).items()]
    rows.append((method, summary["table2"]))
    headers = ["Method", *(h for _, h, _ in TABLE2_COLUMNS)]
    cells = [
        [
            name,
            *(
                "-" if vals.get(k) is None else f"{float(vals[k]):.{d}f}"
                for k, _, d in TABLE2_COLUMNS
            ),
        ]
        for name, vals in rows
    ]
    widths = [max(len(r[i]) for r in [headers, *cells]) for i in range(len(headers))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(
            r[i].ljust(widths[i]) if i == 0 else r[i].rjust(widths[i]) for i in range(len(r))
        )

    out = [line(headers), "  ".join("-" * w for w in widths), *(line(r) for r in cells)]

    def num(key: str) -> str:
        v = summary.get(key)
        return "-" if v is None else f"{float(v):.5f}"

    where = " ".join(x for x in (summary.get("dataset", ""), summary.get("split", "")) if x)
    out.append("")
    out.append(
        f"{method}: n = {summary['n']}{f' ({where})' if where else ''}, "
        f"SPEED score {num('speed_score')}, SPEED+ score {num('speedplus_score')}, "
        f"relative e_T mean {num('mean_t_rel')} / median {num('median_t_rel')}"
    )
    return "\n".join(out)
