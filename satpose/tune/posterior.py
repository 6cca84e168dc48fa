"""The paper's final step (Sec. IV.D.9): one GP over all finished trials, and the optimum
of its posterior mean, the "stable" optimum, which is less swayed by one lucky noisy
evaluation than the best observed trial.

The GP is the sampler's (:func:`satpose.tune.sampler.fit_gp`) in Optuna's transformed
space (log-scaled ranges, integers relaxed, categoricals one-hot), normalised to the unit
cube; the reported parameters are mapped back (rounded, in range) and the prediction is
made at those mapped-back values.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
import torch
from optuna._transform import _SearchSpaceTransform  # the transform BoTorchSampler uses
from optuna.trial import FrozenTrial, TrialState

from satpose.tune.config import ParamSpec
from satpose.tune.sampler import fit_gp
from satpose.tune.space import distributions


@dataclass
class StudyGP:
    """A GP fitted to a study's finished trials (values as stored: log scores by default)."""

    model: Any
    transform: _SearchSpaceTransform
    bounds: torch.Tensor  # (2, d) in the transformed space
    trials: list[FrozenTrial]
    x_unit: torch.Tensor  # (n, d)
    y: torch.Tensor  # (n, 1)

    def to_unit(self, params: dict[str, Any]) -> torch.Tensor:
        x = torch.from_numpy(self.transform.transform(params)).to(torch.float64)
        return (x - self.bounds[0]) / (self.bounds[1] - self.bounds[0])

    def from_unit(self, x_unit: torch.Tensor) -> dict[str, Any]:
        x = self.bounds[0] + x_unit.clamp(0, 1) * (self.bounds[1] - self.bounds[0])
        params = self.transform.untransform(x.detach().cpu().numpy())
        return {k: v.item() if isinstance(v, np.generic) else v for k, v in params.items()}

    def predict(self, x_unit: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and standard deviation of the objective (n,) at unit points (n, d)."""
        with torch.no_grad():
            post = self.model.posterior(x_unit.reshape(-1, self.bounds.shape[1]))
            return (
                post.mean.reshape(-1).numpy(),
                post.variance.clamp_min(0).sqrt().reshape(-1).numpy(),
            )


def finished_trials(study: optuna.Study, space: dict[str, ParamSpec]) -> list[FrozenTrial]:
    """Complete trials that carry every parameter of the space."""
    return [
        t
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if all(name in t.params for name in space) and t.value is not None
    ]


def min_trials(space: dict[str, ParamSpec]) -> int:
    """Complete trials the final GP needs: d + 1, d the dimension of the transformed
    space (one per numeric hyperparameter, one per category of a categorical one)."""
    return int(_SearchSpaceTransform(distributions(space)).bounds.shape[0]) + 1


def fit_study_gp(study: optuna.Study, space: dict[str, ParamSpec]) -> StudyGP | None:
    """The GP over all finished trials, or None with fewer than :func:`min_trials`."""
    trials = finished_trials(study, space)
    trans = _SearchSpaceTransform(distributions(space))
    bounds = torch.from_numpy(trans.bounds).to(torch.float64).T.contiguous()
    if len(trials) < min_trials(space):
        return None
    x = torch.from_numpy(np.stack([trans.transform(t.params) for t in trials]))
    x_unit = ((x - bounds[0]) / (bounds[1] - bounds[0])).to(torch.float64)
    y = torch.tensor([[t.value] for t in trials], dtype=torch.float64)
    return StudyGP(fit_gp(x_unit, y), trans, bounds, trials, x_unit, y)


def stable_optimum(gp: StudyGP, *, num_restarts: int = 20, raw_samples: int = 1024) -> dict:
    """Minimum of the GP posterior mean: parameters, predicted value and its std."""
    from botorch.acquisition import PosteriorMean
    from botorch.optim import optimize_acqf

    d = gp.bounds.shape[1]
    unit = torch.stack([torch.zeros(d), torch.ones(d)]).to(torch.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x_opt, _ = optimize_acqf(
            PosteriorMean(gp.model, maximize=False),
            bounds=unit,
            q=1,
            num_restarts=num_restarts,
            raw_samples=raw_samples,
        )
    # Candidates: the optimiser's point and every observed point, each mapped back to a
    # valid parameter set (rounded integers, chosen categories) and predicted there.
    candidates = [gp.from_unit(x_opt.reshape(-1))] + [gp.from_unit(x) for x in gp.x_unit]
    xs = torch.stack([gp.to_unit(p) for p in candidates])
    mean, std = gp.predict(xs)
    i = int(np.argmin(mean))
    return {
        "params": candidates[i],
        "predicted_value": float(mean[i]),
        "predicted_std": float(std[i]),
        "n_trials": len(gp.trials),
    }


def best_observed(study: optuna.Study, space: dict[str, ParamSpec]) -> dict | None:
    """The best finished trial: number, parameters, value and raw score."""
    trials = finished_trials(study, space)
    if not trials:
        return None
    best = min(trials, key=lambda t: t.value)
    return {
        "trial": best.number,
        "params": best.params,
        "value": float(best.value),
        "score": float(best.user_attrs.get("score", best.value)),
    }


def value_to_score(value: float, log_score: bool) -> float:
    """Undo the log transform of the objective."""
    return math.exp(value) if log_score else value
