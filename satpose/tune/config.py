"""The tune config: search space, objective, sampler and study settings (pydantic).

A YAML file, validated strictly (unknown keys are errors that name the key). The
packaged default, ``satpose/tune/default.yaml``, searches the hyperparameters the paper
names (learning rate, dropout, transformer depth) over ranges satpose chose (the paper
gives none); ``satpose tune default --print-config`` writes it out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from satpose.config.schema import format_errors, read_yaml
from satpose.errors import SatposeError

DEFAULT_CONFIG = Path(__file__).parent / "default.yaml"
#: The packaged tune configs by the name `satpose tune NAME` takes.
PACKAGED = {"default": DEFAULT_CONFIG, "transformer": Path(__file__).parent / "transformer.yaml"}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ParamSpec(_Strict):
    """One hyperparameter: its Optuna distribution and the training-config key it sets."""

    key: str | None = None  # dotted training-config key, e.g. optim.lr (train objective)
    type: Literal["float", "int", "categorical"] = "float"
    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    choices: list[Any] | None = None

    @model_validator(mode="after")
    def _check(self) -> ParamSpec:
        if self.type == "categorical":
            if not self.choices:
                raise ValueError("categorical needs a non-empty 'choices' list")
            return self
        if self.low is None or self.high is None:
            raise ValueError(f"{self.type} needs 'low' and 'high'")
        if self.low > self.high:
            raise ValueError(f"low ({self.low:g}) > high ({self.high:g})")
        if self.low == self.high:
            raise ValueError(f"low = high ({self.low:g}): no range to search")
        if self.log and self.low <= 0:
            raise ValueError(f"log: true needs low > 0 (got low {self.low:g}, high {self.high:g})")
        if self.log and self.step is not None:
            raise ValueError("'step' and 'log' cannot be combined")
        if self.type == "int" and (self.low != int(self.low) or self.high != int(self.high)):
            raise ValueError("int bounds must be whole numbers")
        return self


class TrainObjective(_Strict):
    """One training run per trial; the value is the validation SPEED score."""

    kind: Literal["train"] = "train"
    data: Path | None = None  # dataset root (or --data); relative to the working directory
    preset: str = "quick"
    config: Path | None = None  # a training config merged over the preset
    overrides: dict[str, Any] = {}  # fixed dotted-key overrides for every trial
    minutes: float | None = Field(None, gt=0)  # wall-time cap of each trial's training


class PythonObjective(_Strict):
    """Any ``module:function`` taking the trial's parameters (a dict) and returning a score
    to minimise, e.g. ``satpose.tune.synthetic:branin`` to rehearse a worker setup."""

    kind: Literal["python"]
    target: str
    kwargs: dict[str, Any] = {}


class SamplerConfig(_Strict):
    name: Literal["gp-ucb", "gp-ei", "tpe", "random"] = "gp-ucb"
    seed: int | None = 0  # each worker derives its own seed from this
    options: dict[str, Any] = {}  # e.g. {beta: 2.0, n_startup_trials: 10}


class StudyConfig(_Strict):
    trials: int = Field(30, ge=0)  # finished trials the study should reach (all workers)
    log_score: bool = True  # optimise log(score): satpose's choice (the paper's Eq. 9 logs
    # a different score, its detection KDE ratio)
    heartbeat_interval: int = Field(30, ge=1)  # seconds between a running trial's heartbeats
    grace_period: int = Field(120, ge=1)  # seconds without heartbeat before a trial is stale
    max_retry: int = Field(2, ge=0)  # re-queues of a stale (killed) trial
    poll_seconds: float = Field(5.0, gt=0)  # idle worker's wait for others' last trials


Objective = Annotated[TrainObjective | PythonObjective, Field(discriminator="kind")]


class TuneConfig(_Strict):
    space: dict[str, ParamSpec]
    objective: Objective = TrainObjective()
    sampler: SamplerConfig = SamplerConfig()
    study: StudyConfig = StudyConfig()
    # the configuration a study is measured against (a value for every hyperparameter
    # of the space), e.g. the preset's own: bench/bench_tune_study.py draws it as a line
    baseline: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _check(self) -> TuneConfig:
        if not self.space:
            raise ValueError("space: at least one hyperparameter is needed")
        if self.baseline is not None and set(self.baseline) != set(self.space):
            raise ValueError(f"baseline: needs exactly the space's keys {sorted(self.space)}")
        if self.objective.kind == "train":
            missing = [n for n, p in self.space.items() if not p.key]
            if missing:
                raise ValueError(f"space: {', '.join(missing)} need a 'key' (training-config key)")
        return self


def load_tune_config(path: Path | None = None) -> TuneConfig:
    """Read and validate a tune YAML (the packaged default when ``path`` is None); a bad
    one is a one-line SatposeError naming each bad key."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = read_yaml(path, what="tune config")
    try:
        return TuneConfig.model_validate(data)
    except ValidationError as e:
        msg = format_errors(e, str(path), what="tune config").replace("Value error, ", "")
        raise SatposeError(msg) from None


def with_options(
    cfg: TuneConfig, *, sampler: str | None = None, trial_minutes: float | None = None
) -> TuneConfig:
    """``cfg`` with the command line's ``--sampler`` and ``--trial-minutes`` applied (a
    sampler other than the config's keeps of its options only ``n_startup_trials``,
    which every sampler but ``random`` takes: the same random start for a comparison)."""
    if sampler is not None:
        from satpose.tune.sampler import SAMPLERS

        if sampler not in SAMPLERS:
            raise SatposeError(f"--sampler {sampler!r}: choose one of {', '.join(SAMPLERS)}")
        cfg = cfg.model_copy(update={"sampler": _switched(cfg.sampler, sampler)})
    if trial_minutes is not None:
        if not isinstance(cfg.objective, TrainObjective):
            raise SatposeError("--trial-minutes: only a train objective has a training to cap")
        if not trial_minutes > 0:
            raise SatposeError(f"--trial-minutes {trial_minutes:g}: must be above 0")
        obj = cfg.objective.model_copy(update={"minutes": float(trial_minutes)})
        cfg = cfg.model_copy(update={"objective": obj})
    return cfg


def _switched(current: SamplerConfig, name: str) -> SamplerConfig:
    """``current`` with sampler ``name``; the options of another sampler dropped but
    ``n_startup_trials`` (kept for all but ``random``)."""
    if name == current.name:
        return current
    keep = {} if name == "random" else {"n_startup_trials"}
    options = {k: v for k, v in current.options.items() if k in keep}
    return current.model_copy(update={"name": name, "options": options})
