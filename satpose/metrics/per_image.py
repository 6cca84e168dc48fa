"""The per-image table (``per_image.csv``): its columns, rows, CSV writer and reader,
and :class:`PerImage`, the same table as column arrays.

The layout is a shared contract of ``docs/architecture.md``. To add a column: name it
in :data:`PER_IMAGE_COLUMNS` (and in :data:`TEXT_COLUMNS` when it is not a number)
and fill it in :func:`per_image_table`; the writer, the reader, :class:`PerImage`
and the grouped summaries (:func:`satpose.metrics.summarize_by`) follow. What the
pipeline says of each image (:data:`PIPELINE_COLUMNS`) follows them where the rows
have it, so tables without it (older files, poses scored alone) still read.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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

#: Column groups that form one vector (a quaternion, a translation, a box).
BLOCKS: dict[str, tuple[str, ...]] = {
    "q_gt": ("qw_gt", "qx_gt", "qy_gt", "qz_gt"),
    "r_gt": ("rx_gt", "ry_gt", "rz_gt"),
    "q_est": ("qw_est", "qx_est", "qy_est", "qz_est"),
    "r_est": ("rx_est", "ry_est", "rz_est"),
    "box_gt": ("box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1"),
    "box_est": ("box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1"),
}

#: Columns of ``per_image.csv``, in order.
PER_IMAGE_COLUMNS: tuple[str, ...] = (
    "filename",
    *(name for names in BLOCKS.values() for name in names),
    "iou", "e_rot_deg", "e_t_m", "e_t_rel",
    "score_speed", "score_speedplus", "distance_m",
)  # fmt: skip

#: Optional columns after those: the method that gave the reported pose, the
#: pipeline's confidence and its flag (1: likely wrong, 0: not; empty: no estimate).
PIPELINE_COLUMNS: tuple[str, ...] = ("method", "confidence", "flagged")

#: Columns that hold text; every other column is a float (NaN: no value).
TEXT_COLUMNS: frozenset[str] = frozenset({"filename", "method"})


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
    blocks = {"q_gt": q_gt, "r_gt": r_gt, "q_est": q_est, "r_est": r_est}
    blocks |= {"box_gt": b_gt, "box_est": b_est}
    for block, arr in blocks.items():
        for j, name in enumerate(BLOCKS[block]):
            cols[name] = arr[:, j]
    names = PER_IMAGE_COLUMNS[1:]
    values = zip(*(np.asarray(cols[c], dtype=np.float64).tolist() for c in names), strict=True)
    return [
        {"filename": str(fname), **dict(zip(names, vals, strict=True))}
        for fname, vals in zip(filenames, values, strict=True)
    ]


def _cell(row: Mapping[str, Any], column: str) -> Any:
    """``row[column]``; a pipeline column the row lacks is empty (text) or NaN."""
    if column in PIPELINE_COLUMNS and column not in row:
        return "" if column in TEXT_COLUMNS else math.nan
    return row[column]


def _fmt(x: Any) -> str:
    x = float(x)
    return "" if math.isnan(x) else repr(x)  # repr: shortest text that reads back exactly


def write_per_image_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write ``per_image.csv`` atomically (temp file in the same folder, then rename).

    NaN is written as an empty field; floats round-trip exactly. The
    :data:`PIPELINE_COLUMNS` any row has are written too (empty where a row lacks one).
    """
    extra = [c for c in PIPELINE_COLUMNS if any(c in row for row in rows)]
    columns = [*PER_IMAGE_COLUMNS, *extra]

    def field(row: Mapping[str, Any], c: str) -> str:
        return str(_cell(row, c)) if c in TEXT_COLUMNS else _fmt(_cell(row, c))

    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow([field(row, c) for c in columns])


def _parse(value: str | None) -> float:
    text = (value or "").strip()
    return float(text) if text else math.nan


def read_per_image_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read ``per_image.csv`` back into rows (floats; empty fields are NaN).

    A missing file, a missing column or a field that is not a number is a
    :class:`~satpose.errors.SatposeError` naming the file (and the line).
    """
    path = Path(path)
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            have = reader.fieldnames or []
            missing = [c for c in PER_IMAGE_COLUMNS if c not in have]
            if missing:
                raise SatposeError(f"{path}: not a per-image table (missing {', '.join(missing)})")
            columns = [*PER_IMAGE_COLUMNS, *(c for c in PIPELINE_COLUMNS if c in have)]
            rows = []
            for line, rec in enumerate(reader, start=2):
                try:
                    row = {
                        c: (rec[c] or "") if c in TEXT_COLUMNS else _parse(rec[c]) for c in columns
                    }
                except ValueError as e:
                    raise SatposeError(f"{path}: line {line}: bad number ({e})") from e
                rows.append(row)
    except OSError as e:
        raise SatposeError(f"{path}: cannot read per-image table ({e.strerror or e})") from e
    return rows


def _as_column(name: str, values: Sequence[Any] | np.ndarray) -> np.ndarray:
    return np.asarray(values, dtype=str if name in TEXT_COLUMNS else np.float64).ravel()


@dataclass(frozen=True, eq=False)
class PerImage:
    """A per-image table as column arrays of equal length ``N`` (``len`` is ``N``).

    Float columns are ``float64`` (NaN: no value), :data:`TEXT_COLUMNS` are ``str``
    arrays; ``t["e_rot_deg"]`` is one column, ``t.block("q_gt")`` one of
    :data:`BLOCKS` stacked to ``(N, k)``. Any set of columns is allowed; :meth:`read` checks that a
    file has all of :data:`PER_IMAGE_COLUMNS`.
    """

    columns: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        sizes = {name: len(col) for name, col in self.columns.items()}
        if len(set(sizes.values())) > 1:
            raise ValueError(f"PerImage: columns of different lengths {sizes}")

    @classmethod
    def of(cls, table: PerImage | Sequence[Mapping[str, Any]] | Mapping[str, Any]) -> PerImage:
        """The table given as rows (:func:`per_image_table`, :func:`read_per_image_csv`),
        as a mapping of column name to values, or already as a :class:`PerImage`."""
        if isinstance(table, PerImage):
            return table
        if isinstance(table, Mapping):
            return cls({k: _as_column(k, v) for k, v in table.items()})
        names = list(table[0]) if len(table) else list(PER_IMAGE_COLUMNS)
        names += [c for c in PIPELINE_COLUMNS if c not in names and any(c in r for r in table)]
        return cls({k: _as_column(k, [_cell(row, k) for row in table]) for k in names})

    @classmethod
    def read(cls, path: str | Path) -> PerImage:
        """Read ``per_image.csv`` (see :func:`read_per_image_csv`)."""
        return cls.of(read_per_image_csv(path))

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def block(self, name: str) -> np.ndarray:
        """One of :data:`BLOCKS` as an ``(N, k)`` array."""
        return np.column_stack([self.columns[c] for c in BLOCKS[name]])

    def select(self, rows: np.ndarray) -> PerImage:
        """The rows picked by a boolean mask or an index array."""
        return PerImage({k: v[rows] for k, v in self.columns.items()})

    @property
    def filename(self) -> tuple[str, ...]:
        return tuple(self.columns["filename"].tolist())
