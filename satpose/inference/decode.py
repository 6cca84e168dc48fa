"""From the pose network's raw outputs to poses, for every method the network has.

- ``transformer``: the paper's dual-channel transformer, the crop-relative ``t`` and
  allocentric ``q`` decoded with :func:`satpose.model.pose_param.decode_pose`;
- ``keypoints``: the keypoint heatmaps decoded to sub-pixel keypoints
  (:func:`satpose.model.heatmaps.decode_heatmaps`), mapped to full-image pixels, and
  OpenCV's PnP on them (:func:`satpose.geometry.pnp.solve_pnp`, with the camera's
  distortion);
- ``fused``: PnP also refined from the transformer's pose, the candidate with the
  lower reprojection error kept, and the transformer's pose where PnP finds none or
  where PnP's position is implausible beside the transformer's (see
  :class:`KeypointSettings`).

Numpy and OpenCV only, the same code for the PyTorch and the ONNX Runtime backends.
A network with both heads reports ``fused`` as its pose; every method's pose is kept
(``poses``) for Table II's one-row-per-method comparison.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np

from satpose.errors import SatposeError
from satpose.geometry import Camera, CropTransform
from satpose.geometry.pnp import solve_pnp
from satpose.tango import KEYPOINTS

METHODS = ("transformer", "keypoints", "fused")


@dataclass(frozen=True)
class KeypointSettings:
    """PnP's use of the keypoint head: keypoints with a heatmap confidence below
    ``min_confidence`` are left out; ``ransac_crop_px`` is RANSAC's inlier threshold
    in crop pixels (the keypoints' own units: the same share of the spacecraft at any
    image size or range); a PnP pose needs ``min_inliers`` inliers. The fused pose keeps
    the transformer's where PnP's position lies farther than ``max_t_disagreement``
    times the transformer's range from the transformer's position: the transformer's
    position is learnt long before the keypoints are (a 15-minute run: 9 % median
    error), while PnP on half-learnt keypoints fits a few of them with positions off
    by up to 38 times the range (median 14 on 24 images).

    A run's values are its config's (``model.pose.keypoints``, the same fields and
    defaults: :meth:`from_config`); an export holds them in ``satpose_export.json``
    (``pose.decoding``: :meth:`to_dict`, :meth:`from_dict`)."""

    min_confidence: float = 0.1
    ransac_crop_px: float = 4.0
    min_inliers: int = 6
    max_t_disagreement: float = 0.5

    @classmethod
    def from_config(cls, keypoints) -> KeypointSettings:
        """From a :class:`~satpose.model.config.KeypointHeadConfig`."""
        return cls(
            float(keypoints.min_confidence),
            float(keypoints.ransac_crop_px),
            int(keypoints.min_inliers),
            float(keypoints.max_t_disagreement),
        )

    def to_dict(self) -> dict[str, float | int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping | None) -> KeypointSettings:
        """From :meth:`to_dict`'s fields; those absent (an older export): the defaults."""
        d = d or {}
        base = cls()
        return cls(
            float(d.get("min_confidence", base.min_confidence)),
            float(d.get("ransac_crop_px", base.ransac_crop_px)),
            int(d.get("min_inliers", base.min_inliers)),
            float(d.get("max_t_disagreement", base.max_t_disagreement)),
        )


def decode_transformer(
    outputs: Mapping[str, np.ndarray], crops: Sequence[CropTransform], cameras: Sequence[Camera]
) -> tuple[np.ndarray, np.ndarray]:
    """The crop-relative ``t`` and allocentric ``q`` outputs
    (:mod:`satpose.model.pose_param`) to ``q_vbs2tango (N, 4)`` and ``r (N, 3)``."""
    from satpose.model.pose_param import decode_pose

    t_par = np.asarray(outputs["t"], dtype=np.float64)
    q_par = np.asarray(outputs["q"], dtype=np.float64)
    n = len(crops)
    q, r = np.zeros((n, 4)), np.zeros((n, 3))
    for i, (c, cam) in enumerate(zip(crops, cameras, strict=True)):
        qi, ri = decode_pose(t_par[i : i + 1], q_par[i : i + 1], c, cam)
        q[i], r[i] = qi[0], ri[0]
    return q, r


def heatmap_keypoints(
    heatmaps: np.ndarray, crops: Sequence[CropTransform]
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints ``(N, K, 2)`` in full-image pixels and confidences ``(N, K)`` from the
    heatmap logits ``(N, K, h, w)`` (their stride is the crop width over ``w``)."""
    from satpose.model.heatmaps import decode_heatmaps

    hm = np.asarray(heatmaps, dtype=np.float64)
    uv = np.zeros((*hm.shape[:2], 2))
    conf = np.zeros(hm.shape[:2])
    for i, c in enumerate(crops):
        kp, conf[i] = decode_heatmaps(hm[i], c.out_w / hm.shape[-1])
        uv[i] = c.to_full(kp)
    return uv, conf


def _plausible(r_pnp: np.ndarray, r_prior: np.ndarray, max_rel: float) -> bool:
    """PnP's position within ``max_rel`` times the prior's range of the prior's."""
    return bool(np.linalg.norm(r_pnp - r_prior) <= max_rel * np.linalg.norm(r_prior))


def decode_outputs(
    outputs: Mapping[str, np.ndarray],
    crops: Sequence[CropTransform],
    cameras: Sequence[Camera],
    settings: KeypointSettings | None = None,
    keypoints: np.ndarray | None = None,
) -> dict:
    """Every method's pose from the pose network's outputs (see the module docstring).

    Returns ``q (N, 4)``, ``r (N, 3)``: the reported pose (``fused`` with both heads,
    else the one method there is), ``method (N,)``: which method gave each reported
    pose (``fused`` falls back to ``transformer`` where PnP fails; a keypoint-only
    network reports ``failed`` and NaN there), ``poses``: ``{method: (q, r)}``, and with
    the keypoint head ``keypoints (N, K, 2)`` (full-image pixels),
    ``keypoint_confidence (N, K)``, ``reproj_px (N,)`` (the RMS reprojection error of
    the reported PnP pose; NaN where the reported pose is not a PnP one) and
    ``pnp_ok (N,)`` (keypoints-only PnP found a pose). ``keypoints`` (K, 3) are the
    spacecraft's body points PnP fits (default Tango's 11), one per heatmap.
    """
    ks = settings or KeypointSettings()
    body = KEYPOINTS if keypoints is None else np.asarray(keypoints, dtype=np.float64)
    n = len(crops)
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    out: dict = {}
    if "t" in outputs:
        poses["transformer"] = decode_transformer(outputs, crops, cameras)
    if "heatmaps" in outputs:
        uv, conf = heatmap_keypoints(outputs["heatmaps"], crops)
        if uv.shape[1] != len(body):
            raise SatposeError(
                f"the pose network gives {uv.shape[1]} keypoint heatmaps, the spacecraft has "
                f"{len(body)} keypoints (its spacecraft.json is not the model's)"
            )
        prior = poses.get("transformer")
        q_k, r_k = np.full((n, 4), np.nan), np.full((n, 3), np.nan)
        q_f, r_f = q_k.copy(), r_k.copy()
        reproj, ok_k = np.full(n, np.nan), np.zeros(n, dtype=bool)
        method = np.full(n, "keypoints" if prior is None else "fused", dtype=object)
        for i, cam in enumerate(cameras):
            kw = dict(
                confidence=conf[i],
                min_confidence=ks.min_confidence,
                ransac_px=ks.ransac_crop_px / crops[i].scale,
                min_inliers=min(ks.min_inliers, len(body)),
            )
            res = solve_pnp(uv[i], body, cam, **kw)
            if res.ok:
                q_k[i], r_k[i], ok_k[i], reproj[i] = res.q, res.r, True, res.reproj_px
            if prior is None:
                method[i] = "keypoints" if res.ok else "failed"
                continue
            fused = solve_pnp(uv[i], body, cam, prior=(prior[0][i], prior[1][i]), **kw)
            if fused.ok and _plausible(fused.r, prior[1][i], ks.max_t_disagreement):
                q_f[i], r_f[i], reproj[i] = fused.q, fused.r, fused.reproj_px
            else:  # no PnP pose is reported: no reprojection error either
                q_f[i], r_f[i], method[i] = prior[0][i], prior[1][i], "transformer"
                reproj[i] = np.nan
        poses["keypoints"] = (q_k, r_k)
        if prior is not None:
            poses["fused"] = (q_f, r_f)
        out.update(
            keypoints=uv, keypoint_confidence=conf, reproj_px=reproj, pnp_ok=ok_k, method=method
        )
        if "keypoint_spread" in outputs:  # test-time turns: how far apart they put each
            out["keypoint_spread"] = np.asarray(outputs["keypoint_spread"], dtype=np.float64)
    if not poses:
        raise ValueError("the pose network gave neither t/q nor heatmaps")
    name = "fused" if "fused" in poses else next(iter(poses))
    out.setdefault("method", np.full(n, name, dtype=object))
    out["q"], out["r"] = poses[name]
    out["poses"] = poses
    return out


__all__ = [
    "METHODS",
    "KeypointSettings",
    "decode_outputs",
    "decode_transformer",
    "heatmap_keypoints",
]
