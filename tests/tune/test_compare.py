"""Samplers compared: best-so-far curves from trials.csv, their read-offs, the figure,
and the paired test of two evaluations (hand-computed values)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from satpose.tune.compare import (
    best_so_far,
    compare_studies,
    paired_comparison,
    plot_comparison,
    study_scores,
)


def _study(folder, scores, states=None):
    folder.mkdir(parents=True)
    states = states or ["complete"] * len(scores)
    with (folder / "trials.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["trial", "state", "lr", "score"])
        w.writeheader()
        # written out of order: the reader sorts by trial number
        for i in reversed(range(len(scores))):
            w.writerow({"trial": i, "state": states[i], "lr": 0.1, "score": scores[i]})
    return folder


def test_best_so_far_skips_failed_trials() -> None:
    got = best_so_far([math.nan, 3.0, 4.0, math.nan, 1.0, 2.0])
    assert np.isnan(got[0])
    assert got[1:].tolist() == [3.0, 3.0, 3.0, 1.0, 1.0]
    assert best_so_far([]).size == 0


def test_study_scores_and_read_offs(tmp_path) -> None:
    a = _study(tmp_path / "gp-ucb-s0", [5.0] * 9 + [4.0] + [3.0] * 10 + [2.0] * 10)
    b = _study(
        tmp_path / "gp-ucb-s1",
        [6.0, "", 1.5] + [7.0] * 17,
        states=["complete", "fail", "complete"] + ["complete"] * 17,
    )
    assert study_scores(b)[:3][0] == 6.0 and math.isnan(study_scores(b)[1])
    r = compare_studies({"gp-ucb": [a, b]})["gp-ucb"]
    assert r["studies"] == ["gp-ucb-s0", "gp-ucb-s1"]
    assert r["at"]["10"] == {"per_seed": [4.0, 1.5], "mean": 2.75}
    assert r["at"]["20"] == {"per_seed": [3.0, 1.5], "mean": 2.25}
    assert r["at"]["30"] == {"per_seed": [2.0], "mean": 2.0}  # the second has 20 trials
    plot_comparison({"gp-ucb": r}, tmp_path / "c.png", default=3.5)
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_paired_comparison_hand_computed() -> None:
    base = [{"filename": f"i{k}", "e": v} for k, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    new = [{"filename": f"i{k}", "e": v} for k, v in enumerate([0.5, 2.75, 1.0, 3.0])]
    new.append({"filename": "only-new", "e": 100.0})  # not in base: left out
    p = paired_comparison(new, base, "e")
    d = np.array([-0.5, 0.75, -2.0, -1.0])
    assert p["n"] == 4 and p["mean_difference"] == pytest.approx(-0.6875)
    assert p["median_difference"] == pytest.approx(-0.75)
    assert p["new_mean"] == pytest.approx(1.8125) and p["base_median"] == pytest.approx(2.5)
    # t = mean(d) / (sd(d) / sqrt(n)), two-sided, n - 1 degrees of freedom
    from scipy.stats import t as student

    tval = d.mean() / (d.std(ddof=1) / 2.0)
    assert p["p_ttest"] == pytest.approx(2 * student.sf(abs(tval), 3))
    # Wilcoxon, exact: the ranks of |d| are 1, 2, 4, 3, W+ = 2 (the one positive); of the
    # 16 equally likely sign patterns 3 have W+ <= 2 ({}, {1}, {2}): p = 2 x 3 / 16
    assert p["p_wilcoxon"] == pytest.approx(0.375)
    same = paired_comparison(base, base, "e")
    assert same["p_ttest"] == 1.0 and same["p_wilcoxon"] == 1.0 and same["mean_difference"] == 0
    with pytest.raises(ValueError, match="in common"):
        paired_comparison(new[-1:], base, "e")


def test_a_stale_trial_says_its_worker_stopped_and_names_its_retry() -> None:
    import optuna

    from satpose.tune.config import TuneConfig
    from satpose.tune.plots import trial_rows
    from satpose.tune.study import FAIL_REASON

    cfg = TuneConfig.model_validate({"space": {"x": {"key": "optim.lr", "low": 0.0, "high": 1.0}}})
    dist = {"x": optuna.distributions.FloatDistribution(0.0, 1.0)}
    study = optuna.create_study()
    fail = optuna.trial.TrialState.FAIL
    study.add_trial(optuna.trial.create_trial(state=fail, params={"x": 0.5}, distributions=dist))
    crashed = optuna.trial.create_trial(
        state=fail, params={"x": 0.1}, distributions=dist, user_attrs={FAIL_REASON: "NaN score"}
    )
    study.add_trial(crashed)
    attrs = {"failed_trial": 0, "retry_history": [0]}  # as Optuna's retry callback sets them
    retry = optuna.trial.create_trial(
        value=0.2, params={"x": 0.5}, distributions=dist, system_attrs=attrs
    )
    study.add_trial(retry)
    notes = [r["note"] for r in trial_rows(study, cfg)]
    assert notes[0] == "its worker stopped (no heartbeat); retried as trial 2"
    assert notes[1] == "NaN score" and notes[2] == "retry of trial 0"


def test_budget_check_ranks_the_points_scored_at_both_budgets() -> None:
    from satpose.tune.compare import budget_check

    short = [1.0, 2.0, 3.0, 4.0]
    long = [0.5, 0.7, 0.6, 0.9]  # ranks 1, 3, 2, 4: d^2 sums to 2, rho = 1 - 6 x 2 / 60
    rows = [{"point": i, "params": {}, "steps": 200, "score": v} for i, v in enumerate(short)]
    rows += [{"point": i, "params": {}, "steps": 800, "score": v} for i, v in enumerate(long)]
    rows.append({"point": 4, "params": {}, "steps": 200, "score": 9.0})  # no long run
    r = budget_check(rows)
    assert r["steps"] == [200, 800] and r["n_points"] == 4 and r["baseline_score"] == 1.0
    assert r["spearman"] == pytest.approx(0.8)
    assert budget_check(rows[:2] + rows[4:6])["spearman"] is None  # 2 points: too few
