"""`satpose tune`: Bayesian hyperparameter optimisation (GP-UCB) of a training config."""

from __future__ import annotations

from pathlib import Path

import typer

from satpose.errors import SatposeError


def command(
    config: str = typer.Argument(
        ...,
        help="Tune config YAML (search space, objective, sampler, study), or 'default' for "
        "the packaged one: the paper's space (learning rate, dropout, encoder depth).",
    ),
    study: str = typer.Option(..., "--study", help="Study name; workers sharing it cooperate."),
    storage: str = typer.Option(
        None,
        "--storage",
        help="Where the study lives: sqlite:///FILE (default: OUT/study.db, one process), "
        "journal:FILE (several processes on one machine), or any SQLAlchemy URL such as "
        "postgresql://user@host/db (many machines; the password from PGPASSWORD or "
        "~/.pgpass, not the URL: a password in it is masked in every message). "
        "optuna-dashboard reads the same URL.",
    ),
    trials: int = typer.Option(
        None,
        "--trials",
        min=0,
        help="Finished trials the study should reach, all workers together "
        "(default: study.trials of the config). 0: only refit the GP and redraw the figures.",
    ),
    data: Path = typer.Option(None, "--data", help="Dataset root (default: objective.data)."),
    out: Path = typer.Option(
        None,
        "--out",
        help="Study folder: results, figures, one run folder per trial (default: runs/tune/STUDY).",
    ),
    seed: int = typer.Option(
        None, "--seed", help="Base seed (default: sampler.seed); each worker derives its own."
    ),
    sampler: str = typer.Option(
        None, "--sampler", help="Override sampler.name: gp-ucb, gp-ei, tpe or random."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    report: bool = typer.Option(
        True,
        "--report/--no-report",
        help="At the end, fit the final GP and write results and figures (one worker "
        "is enough; rerun with --trials 0 to redo it).",
    ),
) -> None:
    """Tune training hyperparameters with few evaluations (paper Sec. IV.D.7-9).

    Each trial trains with the trial's hyperparameters and scores the validation SPEED
    score (optimised as log(score)); each finished trial prints its values and the best so
    far. At the end one GP is fitted over all finished trials and the optimum of its
    posterior mean (the "stable optimum") is reported next to the best observed trial, in
    OUT/results.json and in the study's attributes, with trials.csv, trials.png,
    history.png and posterior_slices.png.

    Every worker runs the same command (each gets its own seed). A killed worker's trial
    is re-queued after study.grace_period seconds without heartbeat; rerunning the command
    resumes an interrupted study.
    """
    import warnings

    # torch's deprecation notice, raised while gpytorch imports, says nothing to a user.
    warnings.filterwarnings("ignore", message=".*torch.jit.script.*", category=FutureWarning)
    from satpose.tune import load_tune_config, run_study
    from satpose.tune.config import DEFAULT_CONFIG

    path = DEFAULT_CONFIG if config == "default" else Path(config)
    if not path.is_file():
        raise SatposeError(f"{path}: tune config not found")
    cfg = load_tune_config(path)
    if sampler is not None:
        cfg = cfg.model_copy(update={"sampler": cfg.sampler.model_copy(update={"name": sampler})})
        from satpose.tune.sampler import SAMPLERS

        if sampler not in SAMPLERS:
            raise SatposeError(f"--sampler {sampler!r}: choose one of {', '.join(SAMPLERS)}")
    if not study.strip() or "/" in study:
        raise SatposeError(f"--study {study!r}: a non-empty name without '/' is needed")
    out = out if out is not None else Path("runs") / "tune" / study
    results = run_study(
        cfg,
        study,
        out,
        storage=storage,
        trials=trials,
        data=data,
        seed=seed,
        progress=progress,
        report=report,
    )
    if results is None:
        typer.echo(
            f"study {study}: {trials if trials is not None else cfg.study.trials} trials done"
        )
        return
    best, stable = results["best_observed"], results["stable_optimum"]
    if best is None:
        typer.echo(f"no finished trials yet ({out})")
        return
    typer.echo(
        f"Optimal parameters (best observed, trial {best['trial']}): {best['params']}, "
        f"with score: {best['score']:.5g}"
    )
    if stable is not None:
        typer.echo(
            f"Stable optimum (GP posterior mean over {stable['n_trials']} trials): "
            f"{stable['params']}, predicted score: {stable['predicted_score']:.5g}"
        )
    typer.echo(f"results: {out / 'results.json'}")
