"""Pose from 2-D keypoints: OpenCV's PnP, with the checks a pipeline needs.

OpenCV does the solving (``solvePnPRansac``, then ``solvePnPRefineLM``, both with the
camera's distortion); what is written here is the part no library does for us:
picking the confident keypoints, refusing degenerate or behind-camera solutions with
a reason instead of an exception, refitting on the keypoints that fit best, refining
from a prior pose (the dual-channel transformer's) and choosing between candidates by
reprojection error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satpose.geometry.camera import Camera
from satpose.geometry.projection import project_points
from satpose.geometry.quaternion import matrix_from_quat, quat_from_matrix

MIN_POINTS = 4
#: ``solvePnPRansac``'s flags, one candidate each. OpenCV's RANSAC solves samples of 5
#: with EPnP for any flag but P3P/AP3P and then the inliers with the flag's solver
#: (SQPnP); with AP3P it solves samples of 4 with AP3P, then the inliers with EPnP.
#: With 6 good keypoints of 11, a 4-point sample is all good 3.5 times as often. Each
#: candidate is refitted on the keypoints within ``REFIT_FRACTION`` of the inlier
#: threshold. On the 160-px model shipped before (700 test images of four
#: seeds) the two together took the median rotation error from 1.93-2.12 to 1.64-1.92
#: deg, the median relative translation error from 0.82-1.03 % to 0.69-0.77 %, and the
#: images without a PnP pose from 68 to 57, with as many flips (37); SQPnP alone with
#: the refit gave 1.73-1.99 deg, 0.77-0.88 %, 68 and 37.
RANSAC_SOLVERS = ("SQPNP", "AP3P")
REFIT_FRACTION = 0.5


@dataclass(frozen=True)
class PnPResult:
    """A PnP pose ``q`` (scalar first, body to camera) and ``r`` (metres), or a failure.

    ``ok`` is False when no usable pose was found; ``reason`` then says why and ``q``,
    ``r`` are NaN. ``reproj_px`` is the RMS reprojection error over ``inliers`` (the
    keypoints the pose was fitted to, a boolean mask over all keypoints)."""

    q: np.ndarray
    r: np.ndarray
    ok: bool
    reproj_px: float
    inliers: np.ndarray
    reason: str = ""


def _failed(n: int, reason: str) -> PnPResult:
    nan4, nan3 = np.full(4, np.nan), np.full(3, np.nan)
    return PnPResult(nan4, nan3, False, float("nan"), np.zeros(n, dtype=bool), reason)


def reprojection_rms(
    q: np.ndarray, r: np.ndarray, points: np.ndarray, uv: np.ndarray, camera: Camera
) -> float:
    """RMS distance (px) between ``uv (K, 2)`` and the projection of ``points (K, 3)``;
    inf when a point projects behind the camera or off the distortion model's range."""
    proj = project_points(points, q, r, camera)
    d2 = np.sum((proj - uv) ** 2, axis=-1)
    return float(np.sqrt(np.mean(d2))) if np.all(np.isfinite(d2)) else float("inf")


def _to_pose(rvec: np.ndarray, tvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return quat_from_matrix(R), np.asarray(tvec, dtype=np.float64).reshape(3)


def _to_rvec(q: np.ndarray) -> np.ndarray:
    import cv2

    rvec, _ = cv2.Rodrigues(matrix_from_quat(np.asarray(q, dtype=np.float64)))
    return rvec


def _refine(obj, img, camera: Camera, rvec, tvec) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-10)
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, camera.K, np.asarray(camera.dist), rvec.copy(), tvec.copy(), criteria=crit
    )
    return rvec, tvec


def _ransac(
    obj: np.ndarray, img: np.ndarray, camera: Camera, solver: str, ransac_px: float, need: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(rvec, tvec)`` of RANSAC with OpenCV's ``SOLVEPNP_<solver>``, refined by LM on
    its inliers, then again on those within ``REFIT_FRACTION * ransac_px`` when at
    least ``need`` are; None without ``need`` inliers."""
    import cv2

    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj,
            img,
            camera.K,
            np.asarray(camera.dist),
            flags=getattr(cv2, f"SOLVEPNP_{solver}"),
            reprojectionError=ransac_px,
            iterationsCount=100,
            confidence=0.999,
        )
        if not ok or inl is None or len(inl) < need:
            return None
        sel = np.zeros(len(obj), dtype=bool)
        sel[inl.ravel()] = True
        rvec, tvec = _refine(obj[sel], img[sel], camera, rvec, tvec)
        q, r = _to_pose(rvec, tvec)
        e = np.linalg.norm(project_points(obj, q, r, camera) - img, axis=-1)
        close = e < REFIT_FRACTION * ransac_px  # NaN (off the distortion's range): not close
        if close.sum() >= need:
            rvec, tvec = _refine(obj[close], img[close], camera, rvec, tvec)
        return rvec, tvec
    except cv2.error:
        return None  # degenerate point sets (all keypoints on one spot) raise: no solution


def solve_pnp(
    uv: np.ndarray,
    points: np.ndarray,
    camera: Camera,
    *,
    confidence: np.ndarray | None = None,
    min_confidence: float = 0.0,
    ransac_px: float = 8.0,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
    min_inliers: int = MIN_POINTS,
) -> PnPResult:
    """Pose of a body whose ``points (K, 3)`` are seen at pixels ``uv (K, 2)``.

    Keypoints with a non-finite pixel or a ``confidence`` below ``min_confidence``
    are left out; with fewer than ``min_inliers`` left the result is a failure.
    RANSAC (inlier threshold ``ransac_px``) with each of :data:`RANSAC_SOLVERS` finds
    inliers, Levenberg-Marquardt refines on them and then on the closest of them
    (:func:`_ransac`). With a ``prior = (q, r)``, LM is also started from the prior on
    every usable keypoint; the candidate with the lower truncated squared
    reprojection error over all usable keypoints wins. ``reproj_px`` is the RMS error
    over the winner's inliers (error below ``ransac_px``). A pose with the body behind
    the camera, a non-finite one, or one with fewer than ``min_inliers`` (at least 4)
    inliers is a failure: four or five points are fitted by almost any pose, so a
    pipeline asks for more.
    """
    import cv2

    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(points)
    use = np.all(np.isfinite(uv), axis=1)
    if confidence is not None:
        use &= np.asarray(confidence, dtype=np.float64) >= min_confidence
    need = max(MIN_POINTS, int(min_inliers))
    if use.sum() < need:
        return _failed(n, f"{int(use.sum())} usable keypoints, fewer than {need}")
    obj, img = points[use], uv[use]
    candidates = [c for s in RANSAC_SOLVERS if (c := _ransac(obj, img, camera, s, ransac_px, need))]
    if prior is not None and np.all(np.isfinite(prior[0])) and np.all(np.isfinite(prior[1])):
        rv0 = _to_rvec(prior[0])
        tv0 = np.asarray(prior[1], dtype=np.float64).reshape(3, 1)
        try:
            rvec, tvec = _refine(obj, img, camera, rv0, tv0)
            candidates.append((rvec, tvec))
        except cv2.error:
            pass
    best, best_score = None, np.inf
    for rvec, tvec in candidates:
        q, r = _to_pose(rvec, tvec)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(r))) or r[2] <= 0:
            continue
        e = np.linalg.norm(project_points(obj, q, r, camera) - img, axis=-1)
        if not np.all(np.isfinite(e)):
            continue
        # candidates fitted to different subsets are compared on every usable keypoint
        # with a truncated squared error, so that one outlier cannot decide
        score = float(np.mean(np.minimum(e, ransac_px) ** 2))
        inl = e < ransac_px
        if score < best_score and inl.sum() >= need:
            full = np.zeros(n, dtype=bool)
            full[np.flatnonzero(use)[inl]] = True
            rms = float(np.sqrt(np.mean(e[inl] ** 2)))
            best, best_score = PnPResult(q, r, True, rms, full), score
    if best is None:
        return _failed(n, "no PnP solution in front of the camera")
    return best


__all__ = ["MIN_POINTS", "PnPResult", "reprojection_rms", "solve_pnp"]
