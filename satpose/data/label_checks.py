"""Checks of label contents, the poses and satpose's extras, for ``satpose validate``.

Each check returns findings ``(..., kind, reason)``; :mod:`satpose.data.validate`
turns them into :class:`~satpose.data.validate.Problem` records naming the files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from satpose.data.labels import Label
from satpose.data.layout import unsafe_filename
from satpose.geometry import Camera, project_points
from satpose.tango import KEYPOINTS

QUAT_NORM_TOL = 1e-3
_TOL_PX = 0.5  # boxes may reach half a pixel past the image's outer pixel edges


def pose_findings(
    labels: list[Label], camera: Camera, keypoints: np.ndarray | None = None
) -> list[tuple[int, str, str]]:
    """``(label index, kind, reason)`` for each bad pose of one split, vectorised;
    ``keypoints`` (K, 3): the spacecraft's (default Tango's)."""
    out: list[tuple[int, str, str]] = []
    posed = [i for i, lb in enumerate(labels) if lb.q is not None or lb.r is not None]
    for i in posed:
        lb = labels[i]
        if (lb.q is None) != (lb.r is None):
            missing = "r_Vo2To_vbs_true" if lb.r is None else "the quaternion"
            out.append((i, "incomplete_pose", f"pose has no {missing}"))
    idx = np.array([i for i in posed if labels[i].q is not None and labels[i].r is not None], int)
    if idx.size == 0:
        return out
    q = np.stack([labels[i].q for i in idx])
    r = np.stack([labels[i].r for i in idx])
    with np.errstate(invalid="ignore", over="ignore"):
        norm = np.linalg.norm(q, axis=1)
    q_nan = ~np.all(np.isfinite(q), axis=1)
    q_zero = ~q_nan & (norm < 1e-12)
    q_off = ~q_nan & ~q_zero & (np.abs(norm - 1.0) > QUAT_NORM_TOL)
    r_bad = ~np.all(np.isfinite(r), axis=1)
    behind = ~r_bad & (r[:, 2] <= 0)
    good = ~(q_nan | q_zero | r_bad | behind)
    outside = np.zeros_like(good)
    if np.any(good):
        inside = keypoints_in_frame(q[good], r[good], camera, keypoints)
        outside[good] = ~inside.any(axis=1)
    checks = (  # (which labels, kind, reason for label j), in report order
        (q_nan, "quaternion_nan", lambda j: "quaternion is NaN or infinite"),
        (q_zero, "quaternion_zero", lambda j: "quaternion is zero"),
        (
            q_off,
            "quaternion_not_unit",
            lambda j: f"quaternion norm {norm[j]:.6g} is not 1 (tolerance {QUAT_NORM_TOL:g})",
        ),
        (r_bad, "translation_nonfinite", lambda j: "translation is NaN or infinite"),
        (behind, "behind_camera", lambda j: f"translation z = {r[j, 2]:.6g} m: behind the camera"),
        (
            outside,
            "outside_frame",
            lambda j: f"spacecraft fully outside the frame (r = {np.round(r[j], 3).tolist()} m)",
        ),
    )
    for mask, kind, reason in checks:
        out += [(int(idx[j]), kind, reason(j)) for j in np.flatnonzero(mask)]
    return out


def keypoints_in_frame(
    q: np.ndarray, r: np.ndarray, camera: Camera, keypoints: np.ndarray | None = None
) -> np.ndarray:
    """``(N, K)`` bools: which of the spacecraft's ``keypoints`` (K, 3) (default the 11
    of Tango) project inside the image (pixel centres at integers, so the image spans
    -0.5 .. size - 0.5). Points behind the camera, or folded back by the distortion
    model, count as outside."""
    kp = KEYPOINTS if keypoints is None else keypoints
    uv = project_points(kp, np.atleast_2d(q), np.atleast_2d(r), camera)
    with np.errstate(invalid="ignore"):
        return (
            (uv[..., 0] >= -0.5)
            & (uv[..., 0] <= camera.width - 0.5)
            & (uv[..., 1] >= -0.5)
            & (uv[..., 1] <= camera.height - 0.5)
        )


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def _bbox_reason(b: Any, camera: Camera) -> str | None:
    if not (isinstance(b, list) and len(b) == 4 and all(_is_number(v) for v in b)):
        return f"bbox must be 4 finite numbers, got {b!r}"
    x0, y0, x1, y1 = b
    lo, hx, hy = -0.5 - _TOL_PX, camera.width - 0.5 + _TOL_PX, camera.height - 0.5 + _TOL_PX
    if not (x0 < x1 and y0 < y1):
        return f"bbox {b} needs x_min < x_max and y_min < y_max"
    if not (lo <= x0 and x1 <= hx and lo <= y0 and y1 <= hy):
        return f"bbox {b} is not within the {camera.width}x{camera.height} image"
    return None


def _keypoints_ok(k: Any, n: int) -> bool:
    return (
        isinstance(k, list)
        and len(k) == n
        and all(
            isinstance(p, list) and len(p) == 2 and all(v is None or _is_number(v) for v in p)
            for p in k
        )
    )


def _visible_ok(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(isinstance(x, bool) for x in v)


def extra_findings(
    extra: dict, camera: Camera, root: Path, n_keypoints: int | None = None
) -> list[tuple[str, str, str | None]]:
    """``(kind, reason, file)`` for each bad extra field of one label (bbox, keypoints,
    keypoints_visible, mask); ``file`` is None where the label file is at fault.
    ``n_keypoints``: the spacecraft's (default Tango's 11)."""
    out: list[tuple[str, str, str | None]] = []
    n = len(KEYPOINTS) if n_keypoints is None else int(n_keypoints)
    if "bbox" in extra and (why := _bbox_reason(extra["bbox"], camera)):
        out.append(("bbox", why, None))
    if "keypoints" in extra and not _keypoints_ok(extra["keypoints"], n):
        out.append(
            ("keypoints", f"keypoints must be {n} x [u, v] numbers (null: not projectable)", None)
        )
    if "keypoints_visible" in extra and not _visible_ok(extra["keypoints_visible"], n):
        out.append(("keypoints", f"keypoints_visible must be {n} booleans", None))
    if "mask" in extra:
        m = extra["mask"]
        if not isinstance(m, str) or not m:
            out.append(
                ("mask", f"mask must be a path relative to the dataset root, got {m!r}", None)
            )
        elif why := unsafe_filename(m):
            out.append(("mask", f"mask {m!r}: {why}", None))
        elif not (root / m).is_file():
            out.append(("mask", "mask file is missing", str(root / m)))
    return out


__all__ = ["QUAT_NORM_TOL", "extra_findings", "keypoints_in_frame", "pose_findings"]
