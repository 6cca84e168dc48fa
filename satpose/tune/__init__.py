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
    import optuna

    from satpose.config import TrainConfig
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
    figures, and return the results (best observed, stable optimum, ``not_computed``);
    with ``report`` False, skip that and return None. ``storage`` defaults to
    ``sqlite:///out/study.db``, ``score_fn`` to the config's objective.

    The search space is checked first (SatposeError naming a bad key); with work left,
    the worst-case duration is printed and ``out``/tune_config.yaml written before the
    first trial. An error before any trial removes the ``out`` this call created."""
    from satpose.tune.folder import first_missing, remove_if_unused
    from satpose.tune.objective import check_space
    from satpose.tune.plots import finalise
    from satpose.tune.study import default_storage_url, open_study

    out = Path(out)
    base = check_space(cfg)  # before anything is written
    n = cfg.study.trials if trials is None else trials
    created, study = first_missing(out), None
    try:
        out.mkdir(parents=True, exist_ok=True)
        study = open_study(cfg, study_name, storage or default_storage_url(out), seed)
        _work(study, cfg, base, out, n, data, seed, score_fn, progress)
    except BaseException:
        remove_if_unused(created, study)
        raise
    return finalise(study, cfg, out) if report else None


def _work(
    study: optuna.Study,
    cfg: TuneConfig,
    base: TrainConfig | None,
    out: Path,
    n: int,
    data: Path | None,
    seed: int | None,
    score_fn: ScoreFn | None,
    progress: bool,
) -> None:
    """The trials left until the study has ``n`` finished (inputs checked only then)."""
    from optuna.trial import TrialState

    from satpose.tune.budget import worst_case
    from satpose.tune.folder import save_config
    from satpose.tune.objective import make_score_fn
    from satpose.tune.study import progress as progress_of
    from satpose.tune.study import run_worker

    trials = study.get_trials(deepcopy=False)
    finished = progress_of(trials)[0]
    if finished >= n:
        return
    fn = score_fn if score_fn is not None else make_score_fn(cfg, data)
    took = [
        t.duration.total_seconds()
        for t in trials
        if t.state == TrialState.COMPLETE and t.duration is not None
    ]
    print(worst_case(cfg, base, n - finished, took), flush=True)
    save_config(cfg, out, trials=n, data=data, seed=seed)
    run_worker(study, cfg, fn, out, n, show_progress=progress)
