"""The calibrated confidence: its evidence, the logistic fit and its threshold, the
calibration file and the calibration curve."""

from __future__ import annotations

import math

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


def test_p_wrong_is_the_logistic_of_the_standardised_evidence():
    cal = cf.Calibration((1.0,) * 7, (2.0,) * 7, (0.5, 0, 0, 0, 0, 0, -1.0), 0.25, 0.5, 0, 0, 1, 0)
    x = np.array([[3.0, 0, 0, 0, 0, 0, 5.0]])
    z = 0.5 * (3 - 1) / 2 - 1.0 * (5 - 1) / 2 + 0.25
    assert cal.p_wrong(x)[0] == pytest.approx(1 / (1 + math.exp(-z)))
    assert not cal.flags(x)[0]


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


def test_calibration_file_round_trips_and_refuses_other_evidence(tmp_path):
    from satpose.errors import SatposeError

    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, len(cf.FEATURES)))
    cal = cf.fit(x, np.where(x[:, 0] > 0.5, 30.0, 1.0))
    cal.save(tmp_path)
    again = cf.Calibration.load(tmp_path)
    assert again == cal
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
