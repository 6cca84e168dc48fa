"""What a trial evaluates: a training run (validation SPEED score) or any Python function.

A *score function* maps (parameters, run folder) to a score to minimise; the study turns
it into an Optuna objective (log transform, failure reasons, trial budget).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from satpose.errors import SatposeError
from satpose.tune.config import ParamSpec, PythonObjective, TrainObjective, TuneConfig
from satpose.tune.space import to_overrides

if TYPE_CHECKING:
    from satpose.config import TrainConfig

ScoreFn = Callable[[dict[str, Any], Path], float]


def check_space(cfg: TuneConfig) -> TrainConfig | None:
    """Before any trial: the trials' base training config (preset, config file, fixed
    overrides) resolves, and every space ``key`` is a key that
    :func:`satpose.config.apply_overrides` accepts; a one-line SatposeError naming the
    key otherwise. Returns the base config (None for a python objective)."""
    obj = cfg.objective
    if not isinstance(obj, TrainObjective):
        return None
    from satpose.config import resolve_config

    base = resolve_config(obj.preset, obj.config, obj.overrides)
    tree = base.to_dict()
    for name, spec in cfg.space.items():
        _check_key(tree, f"space.{name}", str(spec.key))
    return base


def _check_key(tree: dict[str, Any], where: str, key: str) -> None:
    """``key`` names a value of ``tree`` the way ``apply_overrides`` walks it: every part
    but the last a section (a mapping), the last a key of it."""
    node: Any = tree
    parts = key.split(".")
    for i, part in enumerate(parts):
        above = ".".join(parts[:i])
        if not isinstance(node, dict):
            why = f"{above!r} is not a config section"
        elif part not in node:
            why = f"no {part!r} in {above!r}" if i else f"no section {part!r}"
        else:
            node = node[part]
            continue
        raise SatposeError(f"{where}: key {key!r} is not a training-config key ({why})")


def train_score_fn(obj: TrainObjective, space: dict[str, ParamSpec], data: Path) -> ScoreFn:
    """One training run per trial, in the trial's own folder (resumed if it was killed);
    the score is the run's best validation SPEED score."""

    def score(params: dict[str, Any], run_dir: Path) -> float:
        from satpose.config import resolve_config
        from satpose.training.api import train
        from satpose.training.runtime import configure_process

        overrides = {**obj.overrides, **to_overrides(params, space)}
        cfg = resolve_config(obj.preset, obj.config, overrides)
        configure_process(cfg)  # the trial's threads and seeds
        result = train(data, run_dir, cfg, minutes=obj.minutes, resume=True, progress=False)
        if result.best_score is None:
            raise SatposeError(f"{run_dir}: training produced no validation score")
        return float(result.best_score)

    return score


def with_steps(obj: TrainObjective, steps: int) -> TrainObjective:
    """``obj`` with each trial's schedule ``steps`` long, validated at its end (a longer
    budget than the study's, e.g. to retrain its optimum)."""
    over = {**obj.overrides, "optim.steps": int(steps), "runtime.val_every_steps": int(steps)}
    return obj.model_copy(update={"overrides": over})


def python_score_fn(obj: PythonObjective) -> ScoreFn:
    """``module:function`` called as ``function(params, **kwargs)``."""
    module_name, sep, attr = obj.target.partition(":")
    if not sep or not module_name or not attr:
        raise SatposeError(f"objective.target {obj.target!r}: expected 'module:function'")
    try:
        fn = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as e:
        raise SatposeError(f"objective.target {obj.target!r}: cannot import ({e})") from None
    if not callable(fn):
        raise SatposeError(f"objective.target {obj.target!r}: not callable")

    def score(params: dict[str, Any], run_dir: Path) -> float:  # noqa: ARG001
        return float(fn(params, **obj.kwargs))

    return score


def make_score_fn(cfg: TuneConfig, data: Path | None = None) -> ScoreFn:
    """The score function the config describes (``data`` overrides ``objective.data``)."""
    obj = cfg.objective
    if isinstance(obj, PythonObjective):
        return python_score_fn(obj)
    data = data if data is not None else obj.data
    if data is None:
        raise SatposeError("objective.data: no dataset given (set it in the config or pass --data)")
    if not Path(data).is_dir():
        raise SatposeError(f"{data}: dataset folder not found")
    return train_score_fn(obj, cfg.space, Path(data))
