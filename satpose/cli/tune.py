"""`satpose tune`: Bayesian hyperparameter optimisation (GP-UCB) of a training config."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from satpose.errors import SatposeError

if TYPE_CHECKING:
    from satpose.tune.config import TuneConfig

ConfigArg = Annotated[
    str,
    typer.Argument(
        help="Tune config YAML (search space, objective, sampler, study), or a packaged "
        "one: 'default' (learning rate, dropout and encoder depth, the hyperparameters "
        "the paper names over ranges satpose chose, on the quick preset, 20 minutes a "
        "trial) or 'transformer' (learning rate, dropout, encoder and decoder depth of "
        "the dual-channel transformer on tango-quick's frozen backbone, 200 steps a trial "
        "on a 160-px crop folder: the study of docs/tuning.md). "
        "'satpose tune default --print-config > tune.yaml' writes one out to edit.",
    ),
]
StudyOpt = Annotated[
    str | None, typer.Option("--study", help="Study name; workers sharing it cooperate.")
]
StorageOpt = Annotated[
    str | None,
    typer.Option(
        "--storage",
        help="Where the study lives: sqlite:///FILE (default: OUT/study.db, one process), "
        "journal:FILE (several processes on one machine), or any SQLAlchemy URL such as "
        "postgresql://user@host/db (many machines; the password from PGPASSWORD or "
        "~/.pgpass, not the URL: a password in it is masked in every message). "
        "optuna-dashboard reads the same URL.",
    ),
]
TrialsOpt = Annotated[
    int | None,
    typer.Option(
        "--trials",
        min=0,
        help="Finished trials the study should reach, all workers together "
        "(default: study.trials of the config). 0: only refit the GP and redraw the figures.",
    ),
]
TrialMinutesOpt = Annotated[
    float | None,
    typer.Option(
        "--trial-minutes",
        help="Wall-time cap of each trial's training, in minutes (overrides "
        "objective.minutes; set-up and the last validation come on top). The worst case, "
        "trials x this, is printed before the first trial.",
    ),
]
DataOpt = Annotated[
    Path | None, typer.Option("--data", help="Dataset root (default: objective.data).")
]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        help="Study folder: results, figures, the config as run (tune_config.yaml), one run "
        "folder per trial (default: runs/tune/STUDY).",
    ),
]
SeedOpt = Annotated[
    int | None,
    typer.Option("--seed", help="Base seed (default: sampler.seed); each worker derives its own."),
]
SamplerOpt = Annotated[
    str | None,
    typer.Option("--sampler", help="Override sampler.name: gp-ucb, gp-ei, tpe or random."),
]
ProgressOpt = Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")]
ReportOpt = Annotated[
    bool,
    typer.Option(
        "--report/--no-report",
        help="At the end, fit the final GP and write results and figures (one worker "
        "is enough; rerun with --trials 0 to redo it).",
    ),
]
PrintConfigOpt = Annotated[
    bool,
    typer.Option(
        "--print-config",
        help="Print the tune config (with its comments) and exit, e.g. "
        "'satpose tune default --print-config > tune.yaml'.",
    ),
]


def command(
    config: ConfigArg,
    study: StudyOpt = None,
    storage: StorageOpt = None,
    trials: TrialsOpt = None,
    trial_minutes: TrialMinutesOpt = None,
    data: DataOpt = None,
    out: OutOpt = None,
    seed: SeedOpt = None,
    sampler: SamplerOpt = None,
    progress: ProgressOpt = True,
    report: ReportOpt = True,
    print_config: PrintConfigOpt = False,
) -> None:
    """Tune training hyperparameters with few evaluations (paper Sec. IV.D.7-9).

    Each trial trains with the trial's hyperparameters and scores the validation SPEED
    score (optimised as log(score)); the worst-case duration is printed before the first
    trial, and each finished trial prints its values and the best so far. At the end one
    GP is fitted over all finished trials and the optimum of its posterior mean (the
    "stable optimum", which needs one more complete trial than the space has
    dimensions) is reported next to the best observed trial, in OUT/results.json and in
    the study's attributes, with trials.csv, trials.png, history.png and
    posterior_slices.png.

    Every worker runs the same command (each gets its own seed). A killed worker's trial
    is re-queued after study.grace_period seconds without heartbeat; rerunning the command
    resumes an interrupted study; OUT/tune_config.yaml reruns it as a new study.

    The samplers compared on the transformer study (GP-UCB, random search, TPE, two
    seeds; the optimum retrained and tested against the baseline), in one command:
    bash scripts/tune_transformer_study.sh (docs/tuning.md).
    """
    path = _config_path(config)
    if print_config:
        typer.echo(path.read_text(), nl=False)
        return
    import warnings

    # torch's deprecation notice, raised while gpytorch imports, says nothing to a user.
    warnings.filterwarnings("ignore", message=".*torch.jit.script.*", category=FutureWarning)
    from satpose.tune import load_tune_config, run_study
    from satpose.tune.config import with_options

    cfg = with_options(load_tune_config(path), sampler=sampler, trial_minutes=trial_minutes)
    if study is None:
        raise SatposeError("--study NAME is needed (workers sharing a name cooperate)")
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
    _echo_results(results, cfg, study, trials, out)


def _config_path(config: str) -> Path:
    from satpose.tune.config import PACKAGED

    path = PACKAGED[config] if config in PACKAGED else Path(config)
    if not path.is_file():
        raise SatposeError(f"{path}: tune config not found")
    return path


def _echo_results(
    results: dict | None, cfg: TuneConfig, study: str, trials: int | None, out: Path
) -> None:
    """The best observed trial, the stable optimum, and what could not be computed."""
    if results is None:
        typer.echo(
            f"study {study}: {trials if trials is not None else cfg.study.trials} trials done"
        )
        return
    best, stable = results["best_observed"], results["stable_optimum"]
    if best is None:
        typer.echo(f"no finished trials yet ({out})")
    else:
        typer.echo(
            f"Optimal parameters (best observed, trial {best['trial']}): {best['params']}, "
            f"with score: {best['score']:.5g}"
        )
    if stable is not None:
        typer.echo(
            f"Stable optimum (GP posterior mean over {stable['n_trials']} trials): "
            f"{stable['params']}, predicted score: {stable['predicted_score']:.5g}"
        )
    by_reason: dict[str, list[str]] = {}
    for name, why in results.get("not_computed", {}).items():
        by_reason.setdefault(why, []).append(name.replace("_", " ") if "." not in name else name)
    for why, names in by_reason.items():
        typer.echo(f"not computed: {', '.join(names)} ({why})")
    typer.echo(f"results: {out / 'results.json'}")
