"""Samplers compared on one objective: best-so-far curves of several studies (one per
sampler and seed, each a ``satpose tune`` folder), their figure, and the paired test of
two evaluations of the same test images (the tuned optimum against the baseline), and
the budget check's rank correlation.

Pure functions over the files ``satpose tune``, ``satpose evaluate`` and
``bench/bench_tune_budget.py`` write (``trials.csv``, ``per_image.csv``,
``budget.json``); ``bench/bench_tune_study.py`` is the command.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Trial numbers at which the curves are read off (the issue's 10 random starts, 20, 30).
CHECKPOINTS = (10, 20, 30)


def study_scores(folder: Path) -> list[float]:
    """The score of each trial of a study folder's ``trials.csv`` in trial order (NaN for
    a trial that failed or has not finished: it spent budget and found nothing)."""
    with (Path(folder) / "trials.csv").open(newline="") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r["trial"]))
    out = []
    for r in rows:
        ok = r["state"] == "complete" and r["score"] not in ("", "nan")
        out.append(float(r["score"]) if ok else math.nan)
    return out


def best_so_far(scores: Sequence[float]) -> np.ndarray:
    """Element i: the lowest finite score among the first i + 1 (NaN before the first)."""
    s = np.asarray(scores, dtype=float)
    filled = np.where(np.isfinite(s), s, np.inf)
    best = np.minimum.accumulate(filled) if len(s) else filled
    return np.where(np.isfinite(best), best, np.nan)


def compare_studies(studies: Mapping[str, Sequence[Path]]) -> dict[str, Any]:
    """Per sampler (its studies are its seeds): each seed's best-so-far curve, and the
    best-so-far at :data:`CHECKPOINTS` per seed and as the mean over the seeds that got
    that far (None where none did)."""
    out: dict[str, Any] = {}
    for name, folders in studies.items():
        curves = [best_so_far(study_scores(f)).tolist() for f in folders]
        at: dict[str, Any] = {}
        for n in CHECKPOINTS:
            vals = [c[n - 1] for c in curves if len(c) >= n and math.isfinite(c[n - 1])]
            at[str(n)] = {"per_seed": vals, "mean": float(np.mean(vals)) if vals else None}
        out[name] = {"studies": [Path(f).name for f in folders], "curves": curves, "at": at}
    return out


def plot_comparison(result: Mapping[str, Any], path: Path, default: float | None = None) -> None:
    """Best-so-far score against trial number: one line per sampler and seed (a sampler
    one colour), the baseline configuration's score as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from satpose.fileio import atomic_path

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
    for i, (name, r) in enumerate(result.items()):
        for j, c in enumerate(r["curves"]):
            x = np.arange(1, len(c) + 1)
            style = ("-", "--", ":", "-.")[j % 4]
            ax.plot(x, c, style, color=f"C{i}", label=f"{name} ({r['studies'][j]})")
    if default is not None:
        ax.axhline(default, color="k", ls="--", lw=1, label="baseline at the same budget")
    ax.set_xlabel("trial")
    ax.set_ylabel("best validation SPEED score so far")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def paired_comparison(
    new: Sequence[Mapping[str, Any]], base: Sequence[Mapping[str, Any]], column: str
) -> dict[str, Any]:
    """``column`` of two evaluations of the same images (rows of ``per_image.csv``,
    matched by filename; lower is better): both means and medians, the mean and median
    of new minus base, and two-sided p-values of the paired t-test and the Wilcoxon
    signed-rank test (SciPy)."""
    from scipy import stats

    b = {r["filename"]: float(r[column]) for r in base}
    pairs = [(float(r[column]), b[r["filename"]]) for r in new if r["filename"] in b]
    if len(pairs) < 2:
        raise ValueError(f"{len(pairs)} images in common: a paired test needs 2 or more")
    x, y = np.array(pairs).T
    d = x - y
    same = bool(np.all(d == 0))
    return {
        "column": column,
        "n": len(d),
        "new_mean": float(x.mean()),
        "base_mean": float(y.mean()),
        "new_median": float(np.median(x)),
        "base_median": float(np.median(y)),
        "mean_difference": float(d.mean()),
        "median_difference": float(np.median(d)),
        "p_ttest": 1.0 if same else float(stats.ttest_rel(x, y).pvalue),
        "p_wilcoxon": 1.0 if same else float(stats.wilcoxon(x, y).pvalue),
    }


def budget_check(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """bench/bench_tune_budget.py's rows (point, params, steps, score): the budgets, the
    baseline's (point 0) score at the short one, and Spearman's rank correlation (SciPy)
    over the points scored at both."""
    from scipy.stats import spearmanr

    steps = sorted({r["steps"] for r in rows})
    by = {(r["point"], r["steps"]): r["score"] for r in rows}
    pts = sorted({p for p, _ in by if all((p, b) in by for b in steps)})
    rho = p = None
    if len(steps) == 2 and len(pts) >= 3:
        res = spearmanr([by[(q, steps[0])] for q in pts], [by[(q, steps[1])] for q in pts])
        rho, p = float(res.statistic), float(res.pvalue)
    return {
        "steps": steps,
        "n_points": len(pts),
        "rows": list(rows),
        "baseline_score": by.get((0, steps[0])) if steps else None,
        "spearman": rho,
        "spearman_p": p,
    }
