"""Optuna samplers by name; ``gp-ucb`` is the paper's GP-UCB (Sec. IV.D.7-9).

``gp-ucb`` is optuna-integration's :class:`BoTorchSampler` with the candidates function
below: a BoTorch ``SingleTaskGP`` (Matern-5/2 ARD kernel in a ScaleKernel, learned
Gaussian noise: the paper's Matern + white-noise kernel, Eq. 14-16), float64, inputs
normalised to the unit cube, outputs standardised, and an Upper Confidence Bound
acquisition optimised with ``optimize_acqf``.

Sign and beta conventions
-------------------------
Optuna studies here *minimise* (log SPEED score). BoTorchSampler hands the candidates
function the negated objective, so the function *maximises* ``g = -f`` and the
acquisition is ``UCB_g(x) = mu_g(x) + sqrt(beta) * sigma(x)``, which is the lower
confidence bound ``mu_f(x) - sqrt(beta) * sigma(x)`` of the objective. ``beta`` follows
BoTorch's convention (the square root multiplies sigma), in units of the standardised
objective. While other workers' trials are running, their parameters are pending points
of a Monte-Carlo qUCB (same mean + sqrt(beta) sigma trade-off, in expectation), so
parallel workers do not propose the same point.
"""

from __future__ import annotations

import math
import warnings
from functools import partial
from typing import TYPE_CHECKING, Any

from satpose.errors import SatposeError

if TYPE_CHECKING:
    import optuna
    import torch
    from botorch.models import SingleTaskGP

SAMPLERS = ("gp-ucb", "gp-ei", "tpe", "random")
DEFAULT_BETA = 2.0
N_INITIAL = 10  # the paper's n_initial_samples


def fit_gp(train_x_unit: torch.Tensor, train_y: torch.Tensor) -> SingleTaskGP:
    """Fit the paper's GP: Matern-5/2 ARD (scaled) + learned Gaussian noise, float64.

    ``train_x_unit`` (n, d) lies in the unit cube; ``train_y`` (n, 1) is standardised by
    the model's outcome transform (posteriors come back in the original units).
    """
    import torch
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms.outcome import Standardize
    from botorch.models.utils.gpytorch_modules import (
        get_gaussian_likelihood_with_gamma_prior,
        get_matern_kernel_with_gamma_prior,
    )
    from gpytorch.mlls import ExactMarginalLogLikelihood

    x = train_x_unit.to(torch.float64)
    y = train_y.to(torch.float64).reshape(-1, 1)
    model = SingleTaskGP(
        x,
        y,
        covar_module=get_matern_kernel_with_gamma_prior(ard_num_dims=x.shape[-1]),
        likelihood=get_gaussian_likelihood_with_gamma_prior(),
        outcome_transform=Standardize(m=1),
    )
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    with warnings.catch_warnings():
        # A hard fit is retried by BoTorch and the last iterate kept; no need to shout.
        warnings.simplefilter("ignore")
        fit_gpytorch_mll(mll)
    return model


def ucb_candidates(
    train_x: torch.Tensor,
    train_obj: torch.Tensor,
    train_con: torch.Tensor | None,
    bounds: torch.Tensor,
    pending_x: torch.Tensor | None,
    *,
    beta: float = DEFAULT_BETA,
    num_restarts: int = 10,
    raw_samples: int = 512,
    mc_samples: int = 256,
) -> torch.Tensor:
    """BoTorchSampler ``candidates_func``: the next point by GP-UCB (maximisation).

    Shapes follow optuna-integration: ``train_x`` (n, d) and ``bounds`` (2, d) in Optuna's
    transformed space (log-scaled, integers relaxed), ``train_obj`` (n, 1) to maximise,
    ``pending_x`` (p, d) or None. Returns (1, d). With fewer than d + 1 finished trials the
    GP is not identifiable, so the point is drawn uniformly (BoTorchSampler seeds torch).
    """
    import torch
    from botorch.acquisition import UpperConfidenceBound, qUpperConfidenceBound
    from botorch.optim import optimize_acqf
    from botorch.sampling import SobolQMCNormalSampler
    from botorch.utils.transforms import normalize, unnormalize

    if train_con is not None:
        raise SatposeError("gp-ucb does not support constrained studies")
    if train_obj.shape[-1] != 1:
        raise SatposeError("gp-ucb optimises a single objective")
    bounds = bounds.to(torch.float64)
    d = bounds.shape[-1]
    if train_x.shape[0] < d + 1:
        return unnormalize(torch.rand(1, d, dtype=torch.float64), bounds)

    model = fit_gp(normalize(train_x.to(torch.float64), bounds), train_obj)
    if pending_x is not None and pending_x.shape[0] > 0:
        acqf = qUpperConfidenceBound(
            model,
            beta=beta,
            sampler=SobolQMCNormalSampler(torch.Size([mc_samples])),
            X_pending=normalize(pending_x.to(torch.float64), bounds),
        )
    else:
        acqf = UpperConfidenceBound(model, beta=beta)
    unit = torch.stack([torch.zeros(d), torch.ones(d)]).to(torch.float64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optimisation warnings on flat acquisitions
        x_next, _ = optimize_acqf(
            acqf, bounds=unit, q=1, num_restarts=num_restarts, raw_samples=raw_samples
        )
    return unnormalize(x_next.detach().clamp(0.0, 1.0), bounds)


def make_sampler(
    name: str = "gp-ucb", seed: int | None = None, **options: Any
) -> optuna.samplers.BaseSampler:
    """An Optuna sampler by name: ``gp-ucb`` (default), ``gp-ei``, ``tpe`` or ``random``.

    Options: ``gp-ucb`` takes ``beta`` (default 2.0, mean + sqrt(beta) sigma),
    ``n_startup_trials`` (10 random trials first, as in the paper), ``num_restarts``,
    ``raw_samples`` and ``consider_running_trials`` (default True: running trials are
    pending points). ``gp-ei`` (Optuna's GPSampler, log-EI) and ``tpe`` take their Optuna
    keyword arguments (``n_startup_trials`` defaults to 10 for both). ``random`` takes none.
    """
    import optuna

    if name == "gp-ucb":
        from optuna_integration import BoTorchSampler

        opts = dict(options)
        n_startup = int(opts.pop("n_startup_trials", N_INITIAL))
        running = bool(opts.pop("consider_running_trials", True))
        acq = {k: opts.pop(k) for k in ("beta", "num_restarts", "raw_samples") if k in opts}
        if opts:
            raise SatposeError(f"gp-ucb: unknown sampler options {sorted(opts)}")
        if "beta" in acq and not (math.isfinite(acq["beta"]) and acq["beta"] >= 0):
            raise SatposeError(f"gp-ucb: beta must be finite and >= 0, got {acq['beta']}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return BoTorchSampler(
                candidates_func=partial(ucb_candidates, **acq),
                n_startup_trials=n_startup,
                consider_running_trials=running,
                independent_sampler=optuna.samplers.RandomSampler(seed=seed),
                seed=seed,
            )
    if name == "gp-ei":
        options.setdefault("n_startup_trials", N_INITIAL)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.GPSampler(seed=seed, **options)
    if name == "tpe":
        options.setdefault("n_startup_trials", N_INITIAL)
        return optuna.samplers.TPESampler(seed=seed, **options)
    if name == "random":
        if options:
            raise SatposeError(f"random: takes no options, got {sorted(options)}")
        return optuna.samplers.RandomSampler(seed=seed)
    raise SatposeError(f"unknown sampler {name!r}: choose one of {', '.join(SAMPLERS)}")
