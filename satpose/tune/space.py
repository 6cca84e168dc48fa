"""The search space from the tune config: Optuna distributions, static across trials."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from satpose.tune.config import ParamSpec

if TYPE_CHECKING:
    import optuna
    from optuna.distributions import BaseDistribution


def distribution(spec: ParamSpec) -> BaseDistribution:
    """The Optuna distribution of one hyperparameter."""
    from optuna.distributions import (
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    if spec.type == "categorical":
        return CategoricalDistribution(spec.choices)
    if spec.type == "int":
        step = 1 if spec.step is None else int(spec.step)
        return IntDistribution(int(spec.low), int(spec.high), log=spec.log, step=step)
    return FloatDistribution(spec.low, spec.high, log=spec.log, step=spec.step)


def distributions(space: dict[str, ParamSpec]) -> dict[str, BaseDistribution]:
    """Name to distribution, in config order."""
    return {name: distribution(spec) for name, spec in space.items()}


def suggest(trial: optuna.Trial, space: dict[str, ParamSpec]) -> dict[str, Any]:
    """The trial's value of every hyperparameter (all suggested, in config order, so the
    GP samplers see one static joint space)."""
    out: dict[str, Any] = {}
    for name, s in space.items():
        if s.type == "categorical":
            out[name] = trial.suggest_categorical(name, s.choices)
        elif s.type == "int":
            step = 1 if s.step is None else int(s.step)
            out[name] = trial.suggest_int(name, int(s.low), int(s.high), step=step, log=s.log)
        else:
            out[name] = trial.suggest_float(name, s.low, s.high, step=s.step, log=s.log)
    return out


def to_overrides(params: dict[str, Any], space: dict[str, ParamSpec]) -> dict[str, Any]:
    """Trial parameters to dotted training-config overrides, by each parameter's ``key``."""
    return {space[name].key: value for name, value in params.items() if space[name].key}
