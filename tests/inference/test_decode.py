"""Decoding per method: keypoint heatmaps + PnP recover the pose, the fused estimate
never does worse than its inputs when one of them is wrong, failures fall back."""

from __future__ import annotations

import numpy as np

from satpose.geometry import Camera, angle_between, crop_window, project_points
from satpose.geometry.quaternion import multiply, quat_from_axis_angle
from satpose.inference.decode import decode_outputs
from satpose.model.heatmaps import gaussian_logits
from satpose.model.pose_param import encode_pose
from satpose.tango import KEYPOINTS

CAM = Camera.speed().scaled(960, 600)
S, STRIDE = 128, 4


def _case(seed: int):
    rng = np.random.default_rng(seed)
    q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, np.pi))
    r = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(6, 12)])
    uv = project_points(KEYPOINTS, q, r, CAM)
    box = np.concatenate([uv.min(0), uv.max(0)])
    crop = crop_window(box, (S, S), scale=1.3)
    return q, r, crop


def _outputs(q_t, r_t, q_k, r_k, crop, sharp=True):
    """Network-like outputs: the transformer encoding (q_t, r_t), heatmaps about the
    keypoints of (q_k, r_k) (flat maps when not ``sharp``)."""
    t, qa = encode_pose(q_t, r_t, crop, CAM)
    kp = crop.to_crop(project_points(KEYPOINTS, q_k, r_k, CAM))
    hm = gaussian_logits(kp, (S // STRIDE, S // STRIDE), STRIDE, 4.0)
    if not sharp:
        hm = np.zeros_like(hm)
    return {"t": t, "q": qa, "heatmaps": hm[None]}


def _err(a, b):
    return float(np.degrees(angle_between(a, b)))


def test_keypoints_alone_recover_the_pose() -> None:
    q, r, crop = _case(0)
    out = _outputs(q, r, q, r, crop)
    res = decode_outputs({"heatmaps": out["heatmaps"]}, [crop], [CAM])
    assert res["method"][0] == "keypoints" and res["pnp_ok"][0]
    assert _err(res["q"][0], q) < 0.2 and np.linalg.norm(res["r"][0] - r) < 0.02 * r[2]
    assert res["keypoints"].shape == (1, 11, 2) and res["keypoint_confidence"].min() > 0.5
    assert set(res["poses"]) == {"keypoints"}


def test_fused_is_never_worse_than_its_inputs_when_one_is_wrong() -> None:
    for seed in range(5):
        q, r, crop = _case(seed)
        wrong_q = multiply(quat_from_axis_angle(np.array([0.0, 0, 1]), np.pi), q)  # a flip
        # the transformer flipped, the keypoints right: the fused pose is the keypoints'
        res = decode_outputs(_outputs(wrong_q, r, q, r, crop), [crop], [CAM])
        errs = {m: _err(p[0][0], q) for m, p in res["poses"].items()}
        assert res["method"][0] == "fused"
        assert errs["fused"] <= min(errs["transformer"], errs["keypoints"]) + 0.05
        assert errs["fused"] < 0.5
        # the keypoints unusable (flat maps): the fused pose falls back to the transformer's
        res = decode_outputs(_outputs(q, r, q, r, crop, sharp=False), [crop], [CAM])
        assert res["method"][0] == "transformer" and not res["pnp_ok"][0]
        assert _err(res["q"][0], q) < 1e-6 and np.allclose(res["r"][0], r)
        assert np.isnan(res["poses"]["keypoints"][0]).all()  # never written as a pose


def test_keypoint_only_network_reports_failures_as_such() -> None:
    q, r, crop = _case(1)
    flat = {"heatmaps": np.zeros((1, 11, S // STRIDE, S // STRIDE))}
    res = decode_outputs(flat, [crop], [CAM])
    assert res["method"][0] == "failed" and np.isnan(res["q"][0]).all()


def test_fused_keeps_the_transformer_where_pnp_puts_the_body_far_off() -> None:
    """Keypoints consistent with the right attitude at three times the range (what
    PnP on half-learnt keypoints gives): the fused pose stays the transformer's, the
    keypoints' own pose is still reported as theirs."""
    q, r, crop = _case(3)
    res = decode_outputs(_outputs(q, r, q, 3.0 * r, crop), [crop], [CAM])
    assert res["pnp_ok"][0]
    assert np.linalg.norm(res["poses"]["keypoints"][1][0] - 3.0 * r) < 0.05 * np.linalg.norm(r)
    assert res["method"][0] == "transformer" and np.isnan(res["reproj_px"][0])
    assert np.allclose(res["poses"]["fused"][1][0], r) and np.allclose(res["r"][0], r)
    # within the allowed disagreement (10 % farther) the fused pose is PnP's
    res = decode_outputs(_outputs(q, r, q, 1.1 * r, crop), [crop], [CAM])
    assert res["method"][0] == "fused"
    assert np.linalg.norm(res["r"][0] - 1.1 * r) < 0.01 * np.linalg.norm(r)


def test_thresholds_are_the_configs_with_the_same_defaults() -> None:
    """KeypointSettings from a config's keypoint head: the code defaults are the
    config's, so run folders and the shipped model's config (which name none of them)
    decode as before; the JSON form reads back, its absent fields as the defaults."""
    from satpose.config import load_config
    from satpose.inference.decode import KeypointSettings
    from satpose.model.config import KeypointHeadConfig
    from satpose.zoo import resolve_run

    assert KeypointSettings.from_config(KeypointHeadConfig()) == KeypointSettings()
    shipped = load_config(resolve_run("tango-quick") / "config.yaml")
    assert KeypointSettings.from_config(shipped.model.pose.keypoints) == KeypointSettings()
    custom = KeypointHeadConfig(min_confidence=0.3, ransac_crop_px=2.5, min_inliers=8)
    ks = KeypointSettings.from_config(custom)
    assert (ks.min_confidence, ks.ransac_crop_px, ks.min_inliers) == (0.3, 2.5, 8)
    assert KeypointSettings.from_dict(ks.to_dict()) == ks
    assert KeypointSettings.from_dict({"min_inliers": 8}) == KeypointSettings(min_inliers=8)
    assert KeypointSettings.from_dict(None) == KeypointSettings()


def test_non_default_thresholds_change_the_decoding() -> None:
    from satpose.inference.decode import KeypointSettings

    q, r, crop = _case(3)
    out = _outputs(q, r, q, 1.1 * r, crop)  # PnP's position 10 % farther than the transformer's
    assert decode_outputs(out, [crop], [CAM])["method"][0] == "fused"
    tight = KeypointSettings(max_t_disagreement=0.05)
    res = decode_outputs(out, [crop], [CAM], tight)
    assert res["method"][0] == "transformer" and res["pnp_ok"][0]
    # no keypoint confident enough: no PnP pose at all
    res = decode_outputs(out, [crop], [CAM], KeypointSettings(min_confidence=1.0))
    assert res["method"][0] == "transformer" and not res["pnp_ok"][0]
