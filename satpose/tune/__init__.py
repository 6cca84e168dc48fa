"""Bayesian hyperparameter optimisation (paper Sec. IV.D.7-9) on Optuna and BoTorch.

- :func:`make_sampler`: ``gp-ucb`` (the paper's GP-UCB), ``gp-ei``, ``tpe``, ``random``.
- :func:`run_study`: one worker of a study (what ``satpose tune`` runs), then the final
  GP fit and its posterior-mean optimum, the results file and the figures.

Importing this package is cheap; Optuna, BoTorch and torch load on first use.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from satpose.tune.config import TuneConfig, load_tune_config
from satpose.tune.sampler import make_sampler

if TYPE_CHECKING:
    from satpose.tune.objective import ScoreFn

__all__ = ["TuneConfig", "load_tune_config", "make_sampler", "run_study"]


def run_study(
    cfg: TuneConfig,
    study_name: str,
    out: Path,
    *,
    storage: str | None = None,
    trials: int | None = None,
    data: Path | None = None,
    seed: int | None = None,
    score_fn: ScoreFn | None = None,
    progress: bool = True,
    report: bool = True,
) -> dict | None:
    """Run one worker until the study has ``trials`` finished trials (default: the
    config's), then fit the final GP and write ``out``/results.json, trials.csv and the
    figures, and return the results (best observed, stable optimum); with ``report``
    False, skip that and return None. ``storage`` defaults to ``sqlite:///out/study.db``,
    ``score_fn`` to the config's objective."""
    from satpose.tune.objective import make_score_fn
    from satpose.tune.plots import finalise
    from satpose.tune.study import default_storage_url, open_study, run_worker
    from satpose.tune.study import progress as progress_of

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = cfg.study.trials if trials is None else trials
    study = open_study(cfg, study_name, storage or default_storage_url(out), seed)
    if progress_of(study.get_trials(deepcopy=False))[0] < n:  # work left: check inputs now
        fn = score_fn if score_fn is not None else make_score_fn(cfg, data)
        run_worker(study, cfg, fn, out, n, show_progress=progress)
    return finalise(study, cfg, out) if report else None
