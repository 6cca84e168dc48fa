"""The calibrated confidence: its evidence, the logistic fit and its threshold, the
calibration file and the calibration curve."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.inference import confidence as cf


def test_features_by_hand():
    q = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    half = np.array([math.cos(math.radians(45)), 0, 0, math.sin(math.radians(45))])  # 90 deg
    result = {
        "q": q,
        "r": np.array([[0, 0, 10.0], [0, 0, 10.0]]),
        "method": np.array(["fused", "transformer"], dtype=object),
        "reproj_px": np.array([1.5, np.nan]),
        "keypoint_confidence": np.array([[0.5] * 10 + [0.05], [0.05] * 11]),
        "confidence": np.array([0.9, np.nan]),
        "poses": {"transformer": (np.stack([half, q[1]]), np.array([[0, 0, 12.0], [0, 0, 10]]))},
    }
    x = cf.features(result)
    assert x.shape == (2, len(cf.FEATURES))
    np.testing.assert_allclose(x[:, 0], [0, 1])  # fallback
    np.testing.assert_allclose(x[:, 1], [1.5, 0])  # reprojection (none for the fallback)
    np.testing.assert_allclose(x[:, 2], [(10 * 0.5 + 0.05) / 11, 0.05])
    np.testing.assert_allclose(x[:, 3], [1 / 11, 1.0])
    np.testing.assert_allclose(x[:, 4], [0.9, 0.0])
    np.testing.assert_allclose(x[:, 5], [90.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(x[:, 6], [0.2, 0.0])


def test_the_fit_of_the_keypoints_tells_a_pose_from_its_half_turn():
    from satpose.geometry import Camera, matrix_from_quat, project_points
    from satpose.geometry.quaternion import multiply
    from satpose.tango import KEYPOINTS

    cam = Camera.speed().scaled(960, 600)
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    r = np.array([0.3, -0.2, 8.0])
    qf = multiply(q, cf.HALF_TURN_Z)
    rf = r + (matrix_from_quat(q) - matrix_from_quat(qf)) @ cf.TURN_CENTRE
    conf = np.full((1, 11), 0.9)
    true_uv = project_points(KEYPOINTS, q, r, cam)[None]
    res = {"q": q[None], "r": r[None], "keypoints": true_uv, "keypoint_confidence": conf}
    x = cf.features(res, [cam])
    assert x[0, 7] == pytest.approx(0.0, abs=1e-9) and x[0, 8] == pytest.approx(0.0, abs=1e-9)
    # the keypoints of the half-turned pose: the reported one fits them worse than its turn
    flipped = {**res, "keypoints": project_points(KEYPOINTS, qf, rf, cam)[None]}
    x = cf.features(flipped, [cam])
    assert x[0, 7] > 5.0 and x[0, 8] > 100.0
    # no confident keypoint: no fit at all, the worst
    x = cf.features({**res, "keypoint_confidence": np.zeros((1, 11))}, [cam])
    assert x[0, 7] == 1e3
    assert (cf.features(res)[:, 7:] == 0).all()  # without cameras: no such evidence


def test_box_and_keypoint_pose_evidence_by_hand():
    from satpose.geometry import Camera, project_points
    from satpose.geometry.projection import pose_box
    from satpose.tango import KEYPOINTS

    cam = Camera.speed().scaled(960, 600)
    q = np.array([[0.9, 0.1, -0.3, 0.2]])
    q /= np.linalg.norm(q)
    r = np.array([[0.3, -0.2, 8.0]])
    uv = project_points(KEYPOINTS, q[0], r[0], cam)
    box = pose_box(KEYPOINTS, q[0], r[0], cam)
    w = box[2] - box[0]
    uv_off = uv.copy()
    uv_off[:3] += 0.05 * w  # three keypoints 7 % of the box width away
    conf = np.full(11, 0.9)
    conf[3] = 0.05  # one unsure
    quarter = np.array([[np.sqrt(0.5), 0, 0, np.sqrt(0.5)]])
    qk = np.concatenate([quarter, np.full((1, 4), np.nan)])
    res = {
        "q": np.repeat(q, 2, 0),
        "r": np.repeat(r, 2, 0),
        "keypoints": np.stack([uv_off, uv]),
        "keypoint_confidence": np.stack([conf, conf]),
        # the detector's box: the pose's, then one of half its width at the same left
        "box": np.stack([box, [box[0], box[1], box[0] + w / 2, box[3]]]),
        "poses": {"keypoints": (qk, np.repeat(r, 2, 0))},
    }
    x = cf.features(res, [cam, cam])
    col = {f: x[:, cf.FEATURES.index(f)] for f in cf.FEATURES[9:]}
    angle = np.degrees(2 * np.arccos(abs(np.dot(quarter[0], q[0]))))
    np.testing.assert_allclose(col["kp_disagree_deg"], [angle, 180.0], atol=1e-9)
    np.testing.assert_allclose(col["box_miss"], [0.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(col["log_size"], np.log([w / 960, w / 2 / 960]))
    # inliers: confident and within 2 % of the box width (the second's box is half
    # as wide, so its threshold is too)
    np.testing.assert_allclose(col["inlier_share"], [7 / 11, 10 / 11])
    # with no pose: the box missed whole
    none = {**res, "q": np.full((2, 4), np.nan), "r": np.full((2, 3), np.nan)}
    assert (cf.features(none, [cam, cam])[:, cf.FEATURES.index("box_miss")] == 1.0).all()


def test_p_wrong_is_the_logistic_of_the_standardised_evidence():
    n = len(cf.FEATURES)
    w = (0.5, 0, 0, 0, 0, 0, -1.0) + (0,) * (n - 8) + (2.0,)
    cal = cf.Calibration((1.0,) * n, (2.0,) * n, w, 0.25, 0.5, 0, 0, 1, 0)
    x = np.zeros((1, n))
    x[0, [0, 6, -1]] = 3.0, 5.0, 1.5
    z = 0.5 * (3 - 1) / 2 - 1.0 * (5 - 1) / 2 + 2.0 * (1.5 - 1) / 2 + 0.25
    assert cal.p_wrong(x)[0] == pytest.approx(1 / (1 + math.exp(-z)))
    assert not cal.flags(x)[0]


def test_a_calibration_on_fewer_kinds_of_evidence_uses_its_own_columns(tmp_path):
    from satpose.errors import SatposeError

    # an older file, fitted before the last kinds of evidence existed, still loads and
    # reads the columns it was fitted on, by name
    names = ("fallback", "disagree_deg")
    old = cf.Calibration((0.0, 10.0), (1.0, 5.0), (1.0, 2.0), -1.0, 0.5, 0, 0, 1, 0, 10.0, names)
    old.save(tmp_path)
    loaded = cf.Calibration.load(tmp_path)
    x = np.zeros((1, len(cf.FEATURES)))
    x[0, cf.FEATURES.index("fallback")], x[0, cf.FEATURES.index("disagree_deg")] = 1.0, 20.0
    x[0, cf.FEATURES.index("box_miss")] = 99.0  # not one of its columns
    z = 1.0 * 1.0 + 2.0 * (20.0 - 10.0) / 5.0 - 1.0
    assert loaded.p_wrong(x)[0] == pytest.approx(1 / (1 + math.exp(-z)))
    text = (tmp_path / cf.FILE).read_text().replace('"disagree_deg"', '"nope"')
    (tmp_path / cf.FILE).write_text(text)
    with pytest.raises(SatposeError, match="nope"):
        cf.Calibration.load(tmp_path)


def test_fit_flags_the_wrong_poses_where_the_evidence_tells_them():
    rng = np.random.default_rng(0)
    n = 600
    wrong = rng.random(n) < 0.1
    x = rng.normal(size=(n, len(cf.FEATURES)))
    x[:, 0] = wrong & (rng.random(n) < 0.9)  # most wrong poses are fallbacks
    x[:, 5] = np.where(wrong, rng.uniform(20, 170, n), rng.uniform(0, 5, n))
    e_rot = np.where(wrong, 120.0, 2.0)
    cal = cf.fit(x, e_rot, max_false=0.05)
    assert cal.tpr >= 0.95 and cal.fpr <= 0.05 and cal.n_wrong == int(wrong.sum())
    # the threshold holds on new images of the same kind
    x2 = x.copy()
    x2[:, 5] = np.where(wrong, rng.uniform(20, 170, n), rng.uniform(0, 5, n))
    assert cal.flags(x2)[wrong].mean() >= 0.9 and cal.flags(x2)[~wrong].mean() <= 0.1
    with pytest.raises(ValueError, match="both right and wrong"):
        cf.fit(x, np.full(n, 1.0))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.3))
def test_the_threshold_never_flags_more_right_poses_than_allowed(seed, max_false):
    rng = np.random.default_rng(seed)
    n = 200
    x = rng.normal(size=(n, len(cf.FEATURES)))
    e_rot = np.where(rng.random(n) < 0.3, 50.0, 1.0)
    if (e_rot > 10).all() or (e_rot <= 10).all():
        return
    cal = cf.fit(x, e_rot, max_false=max_false)
    right = e_rot <= cf.TARGET_DEG
    assert cal.flags(x)[right].mean() <= max_false + 1e-12
    assert cal.fpr == pytest.approx(cal.flags(x)[right].mean())


def test_cross_validated_flags_are_out_of_sample():
    """Evidence that tells the wrong poses apart: caught out of sample as well; pure
    noise: the fit's own images flatter it, its left-out parts do not; the parts are
    drawn from the seed."""
    rng = np.random.default_rng(3)
    n = 400
    wrong = rng.random(n) < 0.3
    e_rot = np.where(wrong, 60.0, 1.0)
    x = rng.normal(size=(n, len(cf.FEATURES)))
    x[:, 5] = np.where(wrong, 50.0, 1.0) + rng.normal(size=n)
    tpr, fpr = cf.cross_validated(x, e_rot)
    assert tpr == 1.0 and fpr <= 0.1
    noise = rng.normal(size=(n, len(cf.FEATURES)))
    inside = cf.fit(noise, e_rot)
    out = cf.cross_validated(noise, e_rot)
    assert out[0] < inside.tpr
    assert cf.cross_validated(noise, e_rot, seed=1) != out == cf.cross_validated(noise, e_rot)
    with pytest.raises(ValueError, match="both right and wrong"):
        cf.cross_validated(x[:20], np.where(np.arange(20) == 0, 60.0, 1.0), folds=2)


def test_calibration_file_round_trips_and_refuses_other_evidence(tmp_path):
    from satpose.errors import SatposeError

    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, len(cf.FEATURES)))
    cal = cf.fit(x, np.where(x[:, 0] > 0.5, 30.0, 1.0))
    cal.save(tmp_path)
    again = cf.Calibration.load(tmp_path)
    assert again == cal and again.cv_tpr is None
    replace(cal, cv_tpr=0.8, cv_fpr=0.06).save(tmp_path)
    assert cf.Calibration.load(tmp_path) == replace(cal, cv_tpr=0.8, cv_fpr=0.06)
    cal.save(tmp_path)
    np.testing.assert_array_equal(again.p_wrong(x), cal.p_wrong(x))
    assert cf.Calibration.load(tmp_path / "nothing") is None
    text = (tmp_path / cf.FILE).read_text().replace('"fallback"', '"other"')
    (tmp_path / cf.FILE).write_text(text)
    with pytest.raises(SatposeError, match="other evidence"):
        cf.Calibration.load(tmp_path)


def test_reliability_bins_by_hand():
    p = np.array([0.05, 0.05, 0.95, 0.9, 0.5])
    wrong = np.array([False, True, True, True, False])
    r = cf.reliability(p, wrong, bins=10)
    assert r["count"] == [2, 1, 2]
    np.testing.assert_allclose(r["predicted"], [0.05, 0.5, 0.925])
    np.testing.assert_allclose(r["observed"], [0.5, 0.0, 1.0])


def _calibration(threshold: float = 0.5) -> cf.Calibration:
    # p_wrong rises with "fallback": a fallback is flagged, a PnP pose is not
    n = len(cf.FEATURES)
    w = (4.0,) + (0.0,) * (n - 1)
    return cf.Calibration((0.0,) * n, (1.0,) * n, w, -2.0, threshold, 0, 0, 1, 0)


def test_the_pipeline_applies_a_calibration_to_confidence_and_flags():
    from satpose.inference.pipeline import Pipeline

    out = {
        "q": np.array([[1.0, 0, 0, 0]] * 4),
        "r": np.array([[0, 0, 10.0]] * 4),
        "method": np.array(["fused", "transformer", "fused", "fused"], dtype=object),
        "confidence": np.array([0.9, 0.9, 0.01, 0.01]),
        # the detector's own flags: a low confidence (image 2) and no box (image 3)
        "flagged": np.array([False, False, True, True]),
    }
    no_box = np.array([False, False, False, True])
    plain = Pipeline(backend=None, settings=None)._calibrated(dict(out), None, no_box)
    assert "p_wrong" not in plain and (plain["flagged"] == out["flagged"]).all()
    cal = Pipeline(backend=None, settings=None, calibration=_calibration())
    res = cal._calibrated(dict(out), None, no_box)
    p = 1 / (1 + np.exp(-np.array([-2.0, 2.0, -2.0, -2.0])))
    np.testing.assert_allclose(res["p_wrong"], p)
    np.testing.assert_allclose(res["confidence"], 1 - p)
    # calibrated: the fallback and the image without a box; the detector's low
    # confidence is evidence inside p_wrong, no flag of its own
    assert res["flagged"].tolist() == [False, True, False, True]


def test_calibrate_fits_on_labelled_images_and_writes_the_file(
    speed_dataset, tmp_path, monkeypatch
):
    from pathlib import Path
    from types import SimpleNamespace

    from satpose.data.layout import Dataset
    from satpose.evaluation import calibrate as cal_mod
    from satpose.geometry.quaternion import multiply
    from satpose.inference.load import ModelSource

    labels = {lb.filename: lb for lb in Dataset.open(speed_dataset).split("test").labels}
    order = iter(labels.values())

    class Scripted:  # every third pose a half-turn off, and a fallback
        calls = 0

        def infer(self, images, camera):
            n = len(images)
            lbs = [next(order) for _ in range(n)]
            q = np.stack([lb.q for lb in lbs])
            wrong = (np.arange(n) + Scripted.calls) % 3 == 0
            Scripted.calls += n
            q[wrong] = multiply(q[wrong], np.array([0.0, 0, 0, 1]))
            method = np.where(wrong, "transformer", "fused").astype(object)
            return {"q": q, "r": np.stack([lb.r for lb in lbs]), "method": method}

    source = ModelSource("run", tmp_path, "run")
    loaded = SimpleNamespace(pipeline=Scripted(), source=source)
    monkeypatch.setattr("satpose.inference.load.load_pipeline", lambda *a, **k: loaded)
    res = cal_mod.calibrate("run", [speed_dataset], split="test", progress=False)
    assert res.path == tmp_path / cf.FILE and res.path.is_file()
    assert res.calibration.n == len(labels) and res.calibration.n_wrong == (len(labels) + 2) // 3
    assert res.calibration.tpr == 1.0 and res.calibration.fpr == 0.0
    # out of sample too where every part can be left out (the evidence separates them)
    assert (res.calibration.cv_tpr, res.calibration.cv_fpr) in ((1.0, 0.0), (None, None))
    assert cf.Calibration.load(tmp_path) == res.calibration
    # a shipped model's folder is not written into: NAME-calibration/ in the working dir
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    order = iter(labels.values())
    loaded.source = ModelSource("tango-quick", tmp_path / "tango-quick", "shipped")
    res = cal_mod.calibrate("tango-quick", [speed_dataset], split="test", progress=False)
    assert res.path == Path("tango-quick-calibration") / cf.FILE
    assert (work / "tango-quick-calibration" / cf.FILE).is_file()


def test_a_run_s_calibration_travels_to_evaluate_and_the_export(tiny_run, tmp_path):
    import shutil

    pytest.importorskip("onnxruntime")
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.inference.export import export_run
    from satpose.inference.load import load_pipeline

    data, run = tiny_run
    mine = tmp_path / "run"
    shutil.copytree(run, mine, ignore=shutil.ignore_patterns("eval", "report"))
    _calibration(threshold=0.0).save(mine)  # flags every pose
    assert load_pipeline(mine).pipeline.calibration == _calibration(threshold=0.0)
    assert load_pipeline(mine, calibrated=False).pipeline.calibration is None
    res = evaluate_run(mine, data, out=tmp_path / "ev", progress=False)
    m = res.summary
    assert m["n_flagged"] == m["n"] and m["flags"]["flagged_right"] in (None, 1.0)
    export_run(mine, tmp_path / "onnx")
    assert (tmp_path / "onnx" / cf.FILE).is_file()
    assert load_pipeline(tmp_path / "onnx").pipeline.calibration == _calibration(threshold=0.0)


def test_spread_of_the_test_time_turns_by_hand():
    res = {
        "q": np.array([[1.0, 0, 0, 0]] * 2),
        "r": np.array([[0, 0, 10.0]] * 2),
        "keypoint_spread": np.array([[0.0, 0.1, 0.02, 0.06], [0.0] * 4]),
    }
    x = cf.features(res)
    np.testing.assert_allclose(x[:, cf.FEATURES.index("kp_spread")], [0.045, 0.0])
    np.testing.assert_allclose(x[:, cf.FEATURES.index("kp_spread_high")], [0.5, 0.0])
    without = {k: v for k, v in res.items() if k != "keypoint_spread"}
    spread = [cf.FEATURES.index("kp_spread"), cf.FEATURES.index("kp_spread_high")]
    assert (cf.features(without)[:, spread] == 0).all()


def test_recrop_apart_is_the_two_passes_disagreeing_beyond_the_target_angle():
    res = {"q": np.array([[1.0, 0, 0, 0]] * 3), "r": np.array([[0, 0, 10.0]] * 3)}
    col = cf.FEATURES.index("recrop_apart")
    assert (cf.features(res)[:, col] == 0).all()  # no second pass: no such evidence
    x = cf.features(res | {"recrop_deg": np.array([9.99, 10.01, 180.0])})
    np.testing.assert_array_equal(x[:, col], [0.0, 1.0, 1.0])
