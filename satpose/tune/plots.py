"""Study figures (PNG) and the results file: the table of trials, the optimisation history
and GP posterior slices through the stable optimum, one panel per hyperparameter."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch

from satpose.fileio import atomic_path, atomic_write_text
from satpose.tune.config import TuneConfig
from satpose.tune.posterior import (
    StudyGP,
    best_observed,
    finished_trials,
    fit_study_gp,
    min_trials,
    stable_optimum,
    value_to_score,
)
from satpose.tune.study import FAIL_REASON, SCORE, SURPLUS, retries


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def trial_rows(study: optuna.Study, cfg: TuneConfig) -> list[dict[str, Any]]:
    """One row per trial (surplus trials left out): number, state, parameters, score;
    a trial whose worker stopped (it went stale and was re-queued) says so."""
    rows = []
    trials = study.get_trials(deepcopy=False)
    # derived here: Optuna fails a stale trial before satpose could give it a reason, and
    # a finished trial's attributes can no longer be set
    retried = retries(trials)
    for t in trials:
        if t.user_attrs.get(SURPLUS):
            continue
        row: dict[str, Any] = {"trial": t.number, "state": t.state.name.lower()}
        row.update({name: t.params.get(name, "") for name in cfg.space})
        row["score"] = t.user_attrs.get(SCORE, "")
        row["value"] = "" if t.value is None else t.value
        row["seconds"] = "" if t.duration is None else round(t.duration.total_seconds(), 1)
        row["note"] = t.user_attrs.get(FAIL_REASON, "")
        if not row["note"] and t.number in retried:
            row["note"] = f"its worker stopped (no heartbeat); retried as trial {retried[t.number]}"
        if "failed_trial" in t.system_attrs:
            row["note"] = f"retry of trial {t.system_attrs['failed_trial']} {row['note']}".strip()
        rows.append(row)
    return rows


def write_trials_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


def _figure(size: tuple[float, float], ncols: int = 1):  # noqa: ANN202
    # a bare Figure, not pyplot: pyplot keeps every figure in process-wide state
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    return fig, fig.subplots(1, ncols, squeeze=False)[0]


def _save(fig, path: Path) -> None:  # noqa: ANN001
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")


def plot_table(rows: list[dict[str, Any]], path: Path, max_rows: int = 60) -> None:
    """The table of trials as an image (the best ``max_rows`` by score if there are more)."""
    shown = sorted(rows, key=lambda r: (r["score"] == "", r["score"] or 0.0))[:max_rows]
    shown.sort(key=lambda r: r["trial"])
    cols = [c for c in (shown[0] if shown else {"trial": 0}) if c != "value"]
    cells = [[_fmt(r[c])[:40] for c in cols] for r in shown] or [["" for _ in cols]]
    fig, (ax,) = _figure((min(2 + 1.3 * len(cols), 20), 0.6 + 0.28 * len(cells)))
    ax.axis("off")
    table = ax.table(cellText=cells, colLabels=cols, loc="center", cellLoc="right")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1, 1.2)
    _save(fig, path)


def plot_history(study: optuna.Study, cfg: TuneConfig, path: Path) -> None:
    """Score of each finished trial and the best so far, against trial number."""
    done = [t for t in study.get_trials(deepcopy=False) if t.value is not None]
    fig, (ax,) = _figure((7, 4))
    if done:
        n = [t.number for t in done]
        s = [value_to_score(t.value, cfg.study.log_score) for t in done]
        ax.scatter(n, s, s=14, color="tab:blue", label="trial")
        ax.step(n, np.minimum.accumulate(s), where="post", color="tab:red", label="best so far")
        if cfg.study.log_score and min(s) > 0:
            ax.set_yscale("log")
        ax.legend()
    ax.set_xlabel("trial")
    ax.set_ylabel("score (lower is better)")
    ax.set_title(f"{study.study_name}: optimisation history")
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_slices(gp: StudyGP, optimum: dict, cfg: TuneConfig, path: Path, n: int = 100) -> None:
    """GP posterior mean +- 2 sd along each numeric hyperparameter through the stable
    optimum (other hyperparameters held there), with the observed trials."""
    names = [k for k, s in cfg.space.items() if s.type != "categorical"]
    if not names:
        return
    fig, axes = _figure((3.6 * len(names), 3.4), ncols=len(names))
    for ax, name in zip(axes, names, strict=True):
        spec = cfg.space[name]
        if spec.log:
            grid = np.geomspace(spec.low, spec.high, n)
        else:
            grid = np.linspace(spec.low, spec.high, n)
        if spec.type == "int":
            grid = np.unique(np.round(grid)).astype(int)
        pts = [
            {**optimum["params"], name: (int(g) if spec.type == "int" else float(g))} for g in grid
        ]
        mean, std = gp.predict(torch.stack([gp.to_unit(p) for p in pts]))
        lo, mid, hi = mean - 2 * std, mean, mean + 2 * std
        to_score = np.exp if cfg.study.log_score else (lambda v: v)
        ax.fill_between(grid, to_score(lo), to_score(hi), alpha=0.25, color="tab:blue")
        ax.plot(grid, to_score(mid), color="tab:blue", label="GP mean")
        xs = [t.params[name] for t in gp.trials]
        ys = [value_to_score(t.value, cfg.study.log_score) for t in gp.trials]
        ax.scatter(xs, ys, s=10, color="k", alpha=0.6, label="trials")
        ax.axvline(optimum["params"][name], color="tab:red", lw=1, label="stable optimum")
        if spec.log:
            ax.set_xscale("log")
        if cfg.study.log_score:
            ax.set_yscale("log")
        ax.set_xlabel(name)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("score")
    axes[0].legend(fontsize=7)
    fig.suptitle("GP posterior slices through the stable optimum")
    _save(fig, path)


def finalise(study: optuna.Study, cfg: TuneConfig, out: Path) -> dict:
    """The paper's last step (Sec. IV.D.9) and the outputs: results.json, study
    attributes, trials.csv and the PNG figures in ``out``. Returns the results, whose
    ``not_computed`` says which outputs are missing and why (too few trials)."""
    out = Path(out)
    rows = trial_rows(study, cfg)
    states: dict[str, int] = {}
    for r in rows:
        states[r["state"]] = states.get(r["state"], 0) + 1
    results: dict[str, Any] = {
        "study": study.study_name,
        "direction": "minimize",
        "objective": "log(score)" if cfg.study.log_score else "score",
        "trials": states,
        "best_observed": best_observed(study, cfg.space),
        "stable_optimum": None,
    }
    gp = fit_study_gp(study, cfg.space)
    if gp is not None:
        opt = stable_optimum(gp)
        opt["predicted_score"] = value_to_score(opt["predicted_value"], cfg.study.log_score)
        results["stable_optimum"] = opt
    results["not_computed"] = not_computed(study, cfg, gp is not None)
    for key in ("best_observed", "stable_optimum"):
        if results[key] is not None:
            study.set_user_attr(key, json.loads(json.dumps(results[key], default=_jsonable)))

    atomic_write_text(out / "results.json", json.dumps(results, indent=2, default=_jsonable) + "\n")
    write_trials_csv(rows, out / "trials.csv")
    plot_table(rows, out / "trials.png")
    plot_history(study, cfg, out / "history.png")
    if gp is not None:
        plot_slices(gp, results["stable_optimum"], cfg, out / "posterior_slices.png")
    return results


def not_computed(study: optuna.Study, cfg: TuneConfig, fitted: bool) -> dict[str, str]:
    """The outputs :func:`finalise` could not make, each with why (empty when none)."""
    if not fitted:
        have = len(finished_trials(study, cfg.space))
        why = f"needs >= {min_trials(cfg.space)} complete trials, have {have}"
        return {"stable_optimum": why, "posterior_slices.png": why}
    if all(s.type == "categorical" for s in cfg.space.values()):
        return {"posterior_slices.png": "no numeric hyperparameter to slice along"}
    return {}


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")
