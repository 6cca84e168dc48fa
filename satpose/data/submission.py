"""Kelvins challenge submission files (CSV, no header).

- SPEED 2019: one row per image, ``filename, q1, q2, q3, q4, r1, r2, r3`` (test
  images then real_test images);
- SPEED+ 2021: ``domain, filename, q1, q2, q3, q4, r1, r2, r3`` with domain
  ``lightbox`` or ``sunlamp``.

q is ``q_vbs2tango`` (scalar first), r is ``r_Vo2To_vbs_true`` in metres. Floats
are written with Python's shortest round-trip repr, so a file read back gives
bit-identical values.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from satpose.data.labels import Label
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text, read_text

Challenge = Literal["speed", "speedplus"]
SPEEDPLUS_DOMAINS = ("lightbox", "sunlamp")
_NCOLS = {"speed": 8, "speedplus": 9}


@dataclass
class SubmissionRow:
    """One predicted pose. ``domain`` is ``lightbox`` / ``sunlamp`` (SPEED+ only)."""

    filename: str
    q: np.ndarray  # (4,) scalar first
    r: np.ndarray  # (3,) metres
    domain: str | None = None

    def to_label(self) -> Label:
        return Label(self.filename, np.asarray(self.q, float), np.asarray(self.r, float))


def rows_from_labels(labels: Iterable[Label], *, domain: str | None = None) -> list[SubmissionRow]:
    """Submission rows of labels that carry a pose (SatposeError for one without)."""
    rows = []
    for lb in labels:
        if lb.q is None or lb.r is None:
            raise SatposeError(f"{lb.filename}: no pose to submit")
        rows.append(SubmissionRow(lb.filename, lb.q, lb.r, domain))
    return rows


def _check_row(row: SubmissionRow, challenge: Challenge) -> list[str]:
    q = np.asarray(row.q, dtype=np.float64).reshape(-1)
    r = np.asarray(row.r, dtype=np.float64).reshape(-1)
    if not row.filename or any(c in row.filename for c in "\r\n"):
        raise SatposeError(f"{row.filename!r}: invalid filename for a submission")
    if q.shape != (4,) or r.shape != (3,):
        raise SatposeError(f"{row.filename}: q must have 4 and r 3 values")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(r))):
        raise SatposeError(f"{row.filename}: pose is not finite")
    head = [row.filename]
    if challenge == "speedplus":
        if row.domain not in SPEEDPLUS_DOMAINS:
            raise SatposeError(
                f"{row.filename}: SPEED+ rows need domain lightbox or sunlamp, not {row.domain!r}"
            )
        head = [row.domain, row.filename]
    return head + [repr(float(v)) for v in (*q, *r)]


def write_submission(path: Path, rows: Sequence[SubmissionRow], *, challenge: Challenge) -> None:
    """Write a Kelvins submission CSV for ``challenge`` (``speed`` = 2019,
    ``speedplus`` = 2021) atomically, in the order given."""
    if challenge not in _NCOLS:
        raise SatposeError(f"unknown challenge {challenge!r} (expected 'speed' or 'speedplus')")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    seen: set[tuple[str | None, str]] = set()
    for row in rows:
        key = (row.domain, row.filename)
        if key in seen:
            raise SatposeError(f"{path}: {row.filename}: duplicate row in submission")
        seen.add(key)
        writer.writerow(_check_row(row, challenge))
    atomic_write_text(Path(path), buf.getvalue())


def _float(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError as e:
        raise SatposeError(f"{where}: {text!r} is not a number") from e
    if not math.isfinite(v):
        raise SatposeError(f"{where}: {text!r} is not finite")
    return v


def read_submission(path: Path, *, challenge: Challenge | None = None) -> list[SubmissionRow]:
    """Rows of a Kelvins submission CSV; the challenge is told by the column count
    (8: SPEED 2019, 9: SPEED+ 2021) unless given. A header line, if any, is skipped."""
    path = Path(path)
    text = read_text(path)
    rows: list[SubmissionRow] = []
    for lineno, fields in enumerate(csv.reader(io.StringIO(text)), start=1):
        fields = [f.strip() for f in fields]
        if not fields or fields == [""]:
            continue
        where = f"{path}:{lineno}"
        if lineno == 1 and any(f.lower() == "filename" for f in fields):
            continue  # a header written by another tool
        kind = challenge or {8: "speed", 9: "speedplus"}.get(len(fields))
        if kind is None or len(fields) != _NCOLS[kind]:
            want = _NCOLS[challenge] if challenge else "8 (SPEED) or 9 (SPEED+)"
            raise SatposeError(f"{where}: expected {want} columns, got {len(fields)}")
        if challenge is None:
            challenge = kind
        domain = None
        if kind == "speedplus":
            domain, fields = fields[0], fields[1:]
            if domain not in SPEEDPLUS_DOMAINS:
                raise SatposeError(f"{where}: domain must be lightbox or sunlamp, got {domain!r}")
        name, values = fields[0], [_float(v, where) for v in fields[1:]]
        if not name:
            raise SatposeError(f"{where}: empty filename")
        rows.append(SubmissionRow(name, np.array(values[:4]), np.array(values[4:]), domain))
    return rows


__all__ = [
    "SPEEDPLUS_DOMAINS",
    "Challenge",
    "SubmissionRow",
    "read_submission",
    "rows_from_labels",
    "write_submission",
]
