"""A confidence that predicts a wrong pose: a logistic model of "rotation error over
10 deg" on evidence the pipeline already has, calibrated on labelled images.

The evidence of one image (:func:`features`): whether the pose is the transformer's
fallback (PnP found none), PnP's reprojection error and the keypoints' heatmap
confidences, the detector's confidence, how far the transformer's pose lies from the
reported one (in attitude and in position), how well the reported pose explains the
keypoints, and how much better than the same pose turned half about the body's z
axis (the Tango body's near symmetry, about which most of PnP's flips turn), how far
the keypoints-only PnP pose lies from it, how much of the detector's box the pose's
box misses, the box's size, the share of keypoints that are confident inliers of the
reported pose, and how far apart the test-time turns of the crop put the keypoints
(mean, and the share of keypoints they disagree on by more than :data:`SPREAD_HIGH`
of the crop), and whether the second pass about the pose's own box (``recrop``) put
its PnP pose more than :data:`TARGET_DEG` from the first pass's (or either found
none). A wrong pose shows in them: a fallback, keypoints that are unsure or do not
fit, a transformer that disagrees with PnP, a pose that does not fill the box, two
passes that do not agree (right poses come back within about a degree). :func:`fit`
fits the logistic model (SciPy's L-BFGS on the penalised log-loss: a few dozen
numbers, no library's model needed) and picks the threshold that flags as many wrong
poses as it can while flagging at most ``max_false`` of the right ones on
the calibration images. :class:`Calibration` is saved as ``calibration.json`` beside
a model's weights; the pipeline then reports ``p_wrong`` and flags
``p_wrong >= threshold`` or the detector gave no box (its confidence is evidence here,
so its own threshold flags only without a calibration).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

FILE = "calibration.json"
#: What the calibrated probability predicts.
TARGET_DEG = 10.0
FEATURES = (
    "fallback",
    "reproj_px",
    "kp_conf_mean",
    "kp_conf_low",
    "det_conf",
    "disagree_deg",
    "disagree_t_rel",
    "fit_px",
    "flip_ratio",
    "kp_disagree_deg",
    "box_miss",
    "log_size",
    "inlier_share",
    "kp_spread",
    "kp_spread_high",
    "recrop_apart",
)
#: A keypoint the test-time turns disagree on: peaks this share of the crop apart.
SPREAD_HIGH = 0.05
#: An inlier of the reported pose: a confident keypoint within this share of the box's
#: width of its projection.
INLIER_SHARE_OF_BOX = 0.02
#: The half-turn about the body's z axis, under which the Tango body is nearly the
#: same (scalar first), and the body point it turns about (the body's middle).
HALF_TURN_Z = np.array([0.0, 0.0, 0.0, 1.0])
TURN_CENTRE = np.array([0.0, 0.02, 0.16])


def _angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    from satpose.metrics import rotation_error_deg

    return np.asarray(rotation_error_deg(q1, q2), dtype=np.float64).reshape(len(q1))


def _fit_px(uv: np.ndarray, conf: np.ndarray, projected: np.ndarray) -> float:
    """RMS distance (px) of the confident keypoints (0.1 or more) ``uv (K, 2)`` from
    the body's keypoints ``projected (K, 2)`` under a pose (NaN with none, or no pose)."""
    use = conf >= 0.1
    if not use.any():
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((projected[use] - uv[use]) ** 2, axis=1))))


def _projected(result: Mapping, cameras, body: np.ndarray) -> np.ndarray:
    """``(N, K, 2)``: the body's keypoints projected under each reported pose (NaN where
    it is not finite or lies behind the camera): once, for every kind of evidence."""
    from satpose.geometry import project_points

    out = np.full((len(result["q"]), len(body), 2), np.nan)
    for i, cam in enumerate(cameras):
        q, r = np.asarray(result["q"][i]), np.asarray(result["r"][i])
        if np.isfinite(q).all() and np.isfinite(r).all() and r[2] > 0:
            out[i] = project_points(body, q, r, cam)
    return out


def _pose_fit(result: Mapping, cameras, spacecraft, projected: np.ndarray) -> np.ndarray:
    """``(N, 2)``: how well the reported pose explains the keypoints (RMS px, from its
    ``projected`` keypoints), and that over the same for the pose turned half about
    the body's z axis through the spacecraft's centre (near 1: the keypoints cannot
    tell the two apart, the attitude may be flipped)."""
    from satpose.geometry import matrix_from_quat, project_points
    from satpose.geometry.quaternion import multiply

    out = np.zeros((len(result["q"]), 2))
    uv, conf = result["keypoints"], result["keypoint_confidence"]
    body, centre = spacecraft.keypoints, spacecraft.centre
    for i, cam in enumerate(cameras):
        q, r = np.asarray(result["q"][i]), np.asarray(result["r"][i])
        if not (np.isfinite(q).all() and np.isfinite(r).all()):  # no pose: no fit
            out[i] = [np.nan, 1.0]
            continue
        qf = multiply(q, HALF_TURN_Z)
        rf = r + (matrix_from_quat(q) - matrix_from_quat(qf)) @ centre
        e = _fit_px(uv[i], conf[i], projected[i])
        ef = _fit_px(uv[i], conf[i], project_points(body, qf, rf, cam))
        out[i] = [e, e / max(ef, 1e-6)]
    return out


def _box_evidence(result: Mapping, cameras, projected: np.ndarray) -> np.ndarray:
    """``(N, 3)``: how much of the detector's box the reported pose's box (of its
    ``projected`` keypoints) misses (1 - IoU; 1 with no pose), the log of the box's
    width over the image's, and the share of the keypoints that are confident and
    within :data:`INLIER_SHARE_OF_BOX` of the box width of their projection."""
    from satpose.geometry.projection import pixel_box
    from satpose.metrics import bbox_iou

    box = np.asarray(result["box"], dtype=np.float64)
    out = np.zeros((len(box), 3))
    out[:, 0] = 1.0
    uv, conf = result.get("keypoints"), result.get("keypoint_confidence")
    for i, cam in enumerate(cameras):
        width = max(float(box[i, 2] - box[i, 0]), 1.0) if np.isfinite(box[i]).all() else 1.0
        out[i, 1] = np.log(width / cam.width)
        if not np.isfinite(projected[i]).all():  # no pose
            continue
        pb = pixel_box(projected[i], cam)
        if np.isfinite(pb).all() and np.isfinite(box[i]).all():
            out[i, 0] = 1.0 - float(bbox_iou(box[i], pb))
        if uv is not None:
            d = np.linalg.norm(projected[i] - uv[i], axis=1)
            out[i, 2] = np.mean((d < INLIER_SHARE_OF_BOX * width) & (conf[i] >= 0.1))
    return out


def features(result: Mapping, cameras=None, spacecraft=None) -> np.ndarray:
    """``(N, len(FEATURES))`` evidence of each image from a pipeline result (the dict
    of :meth:`~satpose.inference.pipeline.Pipeline.infer`) and its cameras (one per
    image, for the keypoints' fit of the ``spacecraft``'s keypoints, default Tango);
    missing evidence (no keypoint head, no transformer, no detector confidence, no
    cameras) is 0."""
    q = np.asarray(result["q"], dtype=np.float64)
    n = len(q)
    out = np.zeros((n, len(FEATURES)))
    method = np.asarray(result.get("method", ["pose"] * n)).astype(str)
    out[:, 0] = method == "transformer"
    if "reproj_px" in result:
        out[:, 1] = np.nan_to_num(np.asarray(result["reproj_px"], dtype=np.float64), nan=0.0)
    if "keypoint_confidence" in result:
        conf = np.asarray(result["keypoint_confidence"], dtype=np.float64)
        out[:, 2] = conf.mean(1)
        out[:, 3] = (conf < 0.1).mean(1)
    det = result.get("det_confidence", result.get("confidence"))
    if det is not None:
        out[:, 4] = np.nan_to_num(np.asarray(det, dtype=np.float64), nan=0.0)
    poses = result.get("poses", {})
    if "transformer" in poses and np.isfinite(q).all():
        qt, rt = (np.asarray(a, dtype=np.float64) for a in poses["transformer"])
        r = np.asarray(result["r"], dtype=np.float64)
        out[:, 5] = _angle_deg(qt, q)
        out[:, 6] = np.linalg.norm(rt - r, axis=1) / np.maximum(np.linalg.norm(r, axis=1), 1e-9)
    if "keypoints" in poses and np.isfinite(q).all():
        qk = np.asarray(poses["keypoints"][0], dtype=np.float64)
        found = np.isfinite(qk).all(1)
        out[:, 9] = 180.0  # keypoints-only PnP found no pose: the worst
        if found.any():
            out[found, 9] = _angle_deg(qk[found], q[found])
    if cameras is not None:
        if spacecraft is None:
            from satpose.spacecraft import builtin

            spacecraft = builtin("tango")
        projected = _projected(result, cameras, spacecraft.keypoints)
        if "keypoints" in result:
            out[:, 7:9] = _pose_fit(result, cameras, spacecraft, projected)
            out[:, 7] = np.minimum(np.nan_to_num(out[:, 7], nan=1e3), 1e3)  # no fit: worst
        if "box" in result:
            out[:, 10:13] = _box_evidence(result, cameras, projected)
    if "keypoint_spread" in result:  # with test-time turns
        spread = np.asarray(result["keypoint_spread"], dtype=np.float64)
        out[:, 13], out[:, 14] = spread.mean(1), (spread > SPREAD_HIGH).mean(1)
    if "recrop_deg" in result:  # with the second pass about the pose's own box
        out[:, 15] = np.asarray(result["recrop_deg"], dtype=np.float64) > TARGET_DEG
    return np.nan_to_num(out, nan=0.0, posinf=1e3)


@dataclass(frozen=True)
class Calibration:
    """The fitted model: standardisation, weights, bias and the flag threshold, and
    what they measured on the calibration images (``tpr``: wrong poses flagged,
    ``fpr``: right ones flagged; ``cv_tpr``, ``cv_fpr``: the same out of sample, by
    :func:`cross_validated`, where the calibration was cross-validated)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]
    weights: tuple[float, ...]
    bias: float
    threshold: float
    tpr: float
    fpr: float
    n: int
    n_wrong: int
    target_deg: float = TARGET_DEG
    features: tuple[str, ...] = FEATURES
    cv_tpr: float | None = None
    cv_fpr: float | None = None

    def p_wrong(self, x: np.ndarray) -> np.ndarray:
        """The probability that each pose is more than ``target_deg`` off, from the
        evidence ``x (N, len(FEATURES))`` of :func:`features` (a calibration fitted on
        fewer kinds of evidence, an older file, uses its own columns)."""
        x = np.asarray(x, dtype=np.float64)
        if self.features != FEATURES:
            x = x[:, [FEATURES.index(f) for f in self.features]]
        z = (x - np.array(self.mean)) / np.array(self.std)
        return 1.0 / (1.0 + np.exp(-(z @ np.array(self.weights) + self.bias)))

    def flags(self, x: np.ndarray) -> np.ndarray:
        return self.p_wrong(x) >= self.threshold

    def save(self, folder: Path) -> Path:
        from satpose.fileio import atomic_write_text

        path = Path(folder) / FILE
        atomic_write_text(path, json.dumps(asdict(self), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, folder: Path) -> Calibration | None:
        """A folder's ``calibration.json``, None without one (SatposeError when it is
        not one)."""
        from satpose.errors import SatposeError
        from satpose.fileio import read_json

        path = Path(folder) / FILE
        if not path.is_file():
            return None
        d = read_json(path)
        try:
            d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
            cal = cls(**d)
        except TypeError as e:
            raise SatposeError(f"{path}: not a calibration ({e})") from None
        unknown = [f for f in cal.features if f not in FEATURES]
        if unknown or len({len(cal.features), len(cal.mean), len(cal.weights)}) != 1:
            what = ", ".join(unknown) if unknown else "a weight per kind of evidence"
            raise SatposeError(f"{path}: calibrated on other evidence ({what})")
        return cal


def _logistic(z: np.ndarray, y: np.ndarray, l2: float) -> tuple[np.ndarray, float]:
    """Weights and bias minimising the mean log-loss plus ``l2`` times the squared
    weights, by L-BFGS."""
    from scipy.optimize import minimize

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        s = z @ w[:-1] + w[-1]
        p = 1.0 / (1.0 + np.exp(-s))
        # log(1 + e^s) - y s, computed stably
        value = np.mean(np.logaddexp(0.0, s) - y * s) + l2 * np.sum(w[:-1] ** 2)
        g = p - y
        grad = np.r_[z.T @ g / len(y) + 2 * l2 * w[:-1], g.mean()]
        return float(value), grad

    res = minimize(loss, np.zeros(z.shape[1] + 1), jac=True, method="L-BFGS-B")
    return res.x[:-1], float(res.x[-1])


def fit(
    x: np.ndarray, e_rot_deg: np.ndarray, *, max_false: float = 0.05, l2: float = 1e-3
) -> Calibration:
    """Fit :class:`Calibration` on the evidence ``x (N, F)`` of labelled images and
    their rotation errors; the threshold is the lowest that flags at most
    ``max_false`` of the poses within ``TARGET_DEG`` (ValueError without both kinds)."""
    x = np.asarray(x, dtype=np.float64)
    y = (np.asarray(e_rot_deg, dtype=np.float64) > TARGET_DEG).astype(np.float64)
    if y.sum() == 0 or y.sum() == len(y):
        raise ValueError("calibration needs both right and wrong poses among its images")
    mean, std = x.mean(0), x.std(0)
    std = np.where(std > 1e-12, std, 1.0)
    w, b = _logistic((x - mean) / std, y, l2)
    cal = Calibration(tuple(mean), tuple(std), tuple(w), b, 1.0, 0.0, 0.0, len(y), int(y.sum()))
    p = cal.p_wrong(x)
    right = np.sort(p[y == 0])
    k = int(np.floor(max_false * len(right)))  # at most k right poses at or above it
    threshold = float(np.nextafter(right[-k - 1], np.inf)) if k < len(right) else 0.0
    flagged = p >= threshold
    tpr, fpr = float(flagged[y == 1].mean()), float(flagged[y == 0].mean())
    return Calibration(
        tuple(mean), tuple(std), tuple(w), b, threshold, tpr, fpr, len(y), int(y.sum())
    )


def cross_validated(
    x: np.ndarray,
    e_rot_deg: np.ndarray,
    *,
    max_false: float = 0.05,
    l2: float = 1e-3,
    folds: int = 5,
    seed: int = 0,
) -> tuple[float, float]:
    """What :func:`fit`'s flag catches on images it was not fitted on: the images cut
    into ``folds`` random parts (``seed``), each part flagged by the calibration fitted
    on the others, pooled: ``(share of the wrong poses flagged, share of the right ones
    flagged)``. The shares :func:`fit` reports are of its own images, and optimistic."""
    x, e = np.asarray(x, dtype=np.float64), np.asarray(e_rot_deg, dtype=np.float64)
    wrong = e > TARGET_DEG
    part = np.random.default_rng(seed).permutation(len(x)) % folds
    flagged = np.zeros(len(x), dtype=bool)
    for k in range(folds):
        rest = part != k
        flagged[~rest] = fit(x[rest], e[rest], max_false=max_false, l2=l2).flags(x[~rest])
    return float(flagged[wrong].mean()), float(flagged[~wrong].mean())


def reliability(p: np.ndarray, wrong: np.ndarray, bins: int = 10) -> dict[str, list]:
    """The calibration curve: per bin of predicted probability, its mean prediction,
    the share of wrong poses in it, and its count (empty bins left out)."""
    p, wrong = np.asarray(p, dtype=np.float64), np.asarray(wrong, dtype=bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    out: dict[str, list] = {"predicted": [], "observed": [], "count": []}
    for b in range(bins):
        m = idx == b
        if m.any():
            out["predicted"].append(float(p[m].mean()))
            out["observed"].append(float(wrong[m].mean()))
            out["count"].append(int(m.sum()))
    return out


__all__ = [
    "FEATURES",
    "FILE",
    "TARGET_DEG",
    "Calibration",
    "cross_validated",
    "features",
    "fit",
    "reliability",
]
