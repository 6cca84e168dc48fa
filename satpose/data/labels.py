"""Per-image pose labels as published in SPEED / SPEED+ label files.

A label file is a JSON list of objects. The standard fields are ``filename``,
the attitude ``q_vbs2tango`` (SPEED) or ``q_vbs2tango_true`` (SPEED+), scalar
first, and ``r_Vo2To_vbs_true`` (metres, camera frame). Test files may have no
pose. Any other field is one of satpose's extras (``bbox``, ``keypoints``,
``mask``, ...; see docs/data.md); extras are kept in :attr:`Label.extra` and
written after the standard fields, so other SPEED tools, which index the
standard keys, read satpose's files unchanged.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text, read_json

Layout = Literal["speed", "speedplus"]

#: Attitude key per layout (SPEED 2019 / SPEED+ 2021).
Q_KEY: dict[str, str] = {"speed": "q_vbs2tango", "speedplus": "q_vbs2tango_true"}
#: Position key (the same in both layouts).
R_KEY = "r_Vo2To_vbs_true"
FILENAME_KEY = "filename"
_STANDARD = {FILENAME_KEY, R_KEY, *Q_KEY.values()}
_NUM = (int, float)


@dataclass
class Label:
    """One image's label: its file name, pose (or None) and satpose's extra fields."""

    filename: str
    q: np.ndarray | None = None  # (4,) q_vbs2tango, scalar first
    r: np.ndarray | None = None  # (3,) r_Vo2To_vbs_true, metres
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def has_pose(self) -> bool:
        return self.q is not None and self.r is not None


def _vector(value: Any, n: int, key: str, where: str) -> np.ndarray | None:
    if value is None:
        return None
    # exact type tests: json gives int / float, and bool (a subclass of int) is refused
    if (
        type(value) not in (list, tuple)
        or len(value) != n
        or any(type(v) not in _NUM for v in value)
    ):
        raise SatposeError(f"{where}: {key} must be a list of {n} numbers, got {value!r}")
    return np.asarray(value, dtype=np.float64)


def label_from_dict(d: dict, *, source: str = "") -> Label:
    """A :class:`Label` from one JSON object of either layout.

    Accepts ``q_vbs2tango`` or ``q_vbs2tango_true``; pose fields may be absent.
    Values are not range-checked here (a NaN or non-unit quaternion is read as
    is, so that ``satpose validate`` can report it); wrong types and shapes raise
    :class:`SatposeError` naming ``source``.
    """
    where = source or "label"
    if not isinstance(d, dict):
        raise SatposeError(f"{where}: a label must be a JSON object, got {type(d).__name__}")
    name = d.get(FILENAME_KEY)
    if not isinstance(name, str) or not name:
        raise SatposeError(f"{where}: missing or empty 'filename'")
    where = f"{source}: {name}" if source else name
    q_keys = [k for k in Q_KEY.values() if k in d]
    if len(q_keys) == 2 and d[q_keys[0]] != d[q_keys[1]]:
        raise SatposeError(f"{where}: both {q_keys[0]} and {q_keys[1]} given and they differ")
    q = _vector(d[q_keys[0]], 4, q_keys[0], where) if q_keys else None
    r = _vector(d.get(R_KEY), 3, R_KEY, where)
    extra = {k: v for k, v in d.items() if k not in _STANDARD}
    return Label(name, q, r, extra)


def _plain(value: Any) -> Any:
    """JSON-ready copy of an extra value: numpy arrays and scalars to Python, and
    non-finite floats (e.g. a keypoint behind the camera) to None, so that the file
    stays strict JSON that every parser reads."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return value.as_posix()
    return value


def _pose_list(value: np.ndarray, n: int, key: str, name: str) -> list[float]:
    out = [float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1)]
    if len(out) != n:
        raise SatposeError(f"{name}: {key} needs {n} values, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise SatposeError(f"{name}: {key} is not finite: {out}")
    return out


def label_to_dict(label: Label, layout: Layout) -> dict:
    """The JSON object of ``label`` in ``layout``: standard fields first, in the
    published order (filename, q, r), extras after; pose fields omitted when None.
    A non-finite pose raises SatposeError (it has no place in a label file)."""
    if layout not in Q_KEY:
        raise SatposeError(f"unknown layout {layout!r} (expected 'speed' or 'speedplus')")
    d: dict[str, Any] = {FILENAME_KEY: label.filename}
    if label.q is not None:
        d[Q_KEY[layout]] = _pose_list(label.q, 4, Q_KEY[layout], label.filename)
    if label.r is not None:
        d[R_KEY] = _pose_list(label.r, 3, R_KEY, label.filename)
    for k, v in label.extra.items():
        if k in _STANDARD:
            raise SatposeError(f"{label.filename}: extra field {k!r} clashes with a standard field")
        d[k] = _plain(v)
    return d


def read_labels(path: Path) -> list[Label]:
    """All labels of a SPEED / SPEED+ label file (a JSON list of objects)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, list):
        raise SatposeError(f"{path}: expected a JSON list of labels, got {type(data).__name__}")
    return [label_from_dict(d, source=f"{path}[{i}]") for i, d in enumerate(data)]


def write_labels(path: Path, labels: Sequence[Label], *, layout: Layout) -> None:
    """Write ``labels`` as a ``layout`` label file, one object per line, atomically.

    Floats are written with Python's shortest round-trip repr, so reading the
    file back gives bit-identical values.
    """
    rows = [
        json.dumps(label_to_dict(lb, layout), ensure_ascii=False, allow_nan=False) for lb in labels
    ]
    atomic_write_text(Path(path), "[\n" + ",\n".join(rows) + "\n]\n" if rows else "[]\n")


__all__ = [
    "FILENAME_KEY",
    "Q_KEY",
    "R_KEY",
    "Label",
    "Layout",
    "label_from_dict",
    "label_to_dict",
    "read_labels",
    "write_labels",
]
