"""The paired test that decides whether a fine-tune replaces its starting weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.training.selection import fine_tune_verdict, paired_gain_p, replaces_start


def test_p_value_by_hand():
    # gains 1, 2, 3: mean 2, sd 1, t = 2 sqrt(3) on 2 degrees of freedom, where the
    # t distribution's tail is 0.5 (1 - t / sqrt(t^2 + 2))
    t = 2.0 * math.sqrt(3.0)
    want = 0.5 * (1.0 - t / math.sqrt(t * t + 2.0))
    assert paired_gain_p([1, 2, 3], [0, 0, 0], higher_is_better=True) == pytest.approx(want)
    # a lower score is the gain: the same differences the other way round
    assert paired_gain_p([0, 0, 0], [1, 2, 3], higher_is_better=False) == pytest.approx(want)
    assert paired_gain_p([1, 2, 3], [0, 0, 0], higher_is_better=False) == pytest.approx(1 - want)


def test_no_spread_no_pairs_and_bad_shapes():
    assert paired_gain_p([0.6, 0.7], [0.5, 0.6], higher_is_better=True) == 0.0
    assert paired_gain_p([0.5, 0.6], [0.5, 0.6], higher_is_better=True) == 1.0
    assert paired_gain_p([np.nan], [0.5], higher_is_better=True) == 1.0
    # a pair with a NaN (an image without a box) is left out
    p = paired_gain_p([1, 2, 3, np.nan], [0, 0, 0, 9], higher_is_better=True)
    assert p == paired_gain_p([1, 2, 3], [0, 0, 0], higher_is_better=True)
    with pytest.raises(ValueError, match="against"):
        paired_gain_p([1, 2], [1, 2, 3], higher_is_better=True)


def test_replaces_start():
    noisy_new, noisy_start = [0.9, 0.1, 0.8, 0.3], [0.1, 0.8, 0.2, 0.7]  # mean gain 0.025
    assert replaces_start(noisy_new, None, higher_is_better=True, p_max=0.05)[0]
    ok, p = replaces_start(noisy_new, noisy_start, higher_is_better=True, p_max=0.05)
    assert not ok and 0.05 < p < 1.0
    assert replaces_start(noisy_new, noisy_start, higher_is_better=True, p_max=1.0)[0]
    clear = [v + 0.01 for v in noisy_start]
    assert replaces_start(clear, noisy_start, higher_is_better=True, p_max=0.05) == (True, 0.0)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=3, max_size=30),
    st.floats(0.001, 0.5),
    st.integers(0, 2**31 - 1),
)
def test_more_gain_never_raises_the_p_value(start, shift, seed):
    rng = np.random.default_rng(seed)
    start = np.asarray(start)
    new = start + rng.normal(0.0, 0.1, start.shape)
    p0 = paired_gain_p(new, start, higher_is_better=True)
    p1 = paired_gain_p(new + shift, start, higher_is_better=True)
    assert 0.0 <= p1 <= p0 + 1e-12 <= 1.0 + 1e-12


def test_fine_tune_verdict():
    rows = [{"iou": v, "score_speed": 1.0 - v} for v in (0.9, 0.1, 0.8, 0.3)]
    start = {"iou": [0.1, 0.8, 0.2, 0.7], "score_speed": [0.9, 0.2, 0.8, 0.3]}
    assert fine_tune_verdict(rows, None, "iou", 0.05, 3) == (True, "")  # not a fine-tune
    ok, note = fine_tune_verdict(rows, start, "iou", 0.05, 3)
    assert not ok and "epoch 4's validation mean IoU" in note and "4 images" in note
    ok, note = fine_tune_verdict(rows, start, "score_speed", 0.05, 0)
    assert not ok and "SPEED score" in note
    assert fine_tune_verdict(rows, start, "iou", 1.0, 3) == (True, "")
    ok, note = fine_tune_verdict(rows[:3], start, "iou", 0.05, 3)  # another split: no test
    assert ok and "not the fine-tune start's" in note
