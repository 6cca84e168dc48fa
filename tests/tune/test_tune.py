"""Tuning: samplers, acquisition convention, search space, final GP, study outputs.

Cheap objectives only (no training); each study is a few dozen evaluations at most."""

from __future__ import annotations

import json
import math

import numpy as np
import optuna
import pytest
import torch

from satpose.errors import SatposeError
from satpose.tune import make_sampler, run_study, synthetic
from satpose.tune.config import TuneConfig, load_tune_config
from satpose.tune.space import to_overrides

optuna.logging.set_verbosity(optuna.logging.WARNING)

MIXED_SPACE = {
    "lr": {"key": "optim.lr", "type": "float", "low": 1e-5, "high": 1e-2, "log": True},
    "depth": {
        "key": "model.pose.num_encoder_layers",
        "type": "int",
        "low": 1,
        "high": 7,
        "step": 2,
    },
    "dropout": {"key": "model.pose.dropout", "type": "float", "low": 0.0, "high": 0.5},
    "d_model": {"key": "model.pose.d_model", "type": "categorical", "choices": [64, 128]},
}


# Fewer acquisition restarts than the default, to keep these tests quick.
FAST_UCB = {"n_startup_trials": 4, "num_restarts": 4, "raw_samples": 128}


def _cfg(space: dict, target: str = "satpose.tune.synthetic:quadratic", **study) -> TuneConfig:
    return TuneConfig.model_validate(
        {
            "space": space,
            "objective": {"kind": "python", "target": target},
            "sampler": {"name": "gp-ucb", "seed": 0, "options": FAST_UCB},
            "study": {"heartbeat_interval": 1, "grace_period": 3, **study},
        }
    )


def _branin_study(name: str, seed: int, n: int, **options) -> optuna.Study:
    bounds = synthetic.bounds("branin")
    study = optuna.create_study(sampler=make_sampler(name, seed=seed, **options))
    study.optimize(
        lambda t: synthetic.branin(
            {f"x{i}": t.suggest_float(f"x{i}", lo, hi) for i, (lo, hi) in enumerate(bounds)}
        ),
        n_trials=n,
    )
    return study


def test_make_sampler_names_and_errors() -> None:
    assert type(make_sampler("gp-ucb")).__name__ == "BoTorchSampler"
    assert isinstance(make_sampler("gp-ei", seed=1), optuna.samplers.GPSampler)
    assert isinstance(make_sampler("tpe", seed=1), optuna.samplers.TPESampler)
    assert isinstance(make_sampler("random", seed=1), optuna.samplers.RandomSampler)
    with pytest.raises(SatposeError, match="unknown sampler"):
        make_sampler("cma")
    with pytest.raises(SatposeError, match="unknown sampler options"):
        make_sampler("gp-ucb", kappa=2.0)
    with pytest.raises(SatposeError, match="beta"):
        make_sampler("gp-ucb", beta=-1.0)


def test_proposals_respect_bounds_log_scale_and_steps(monkeypatch) -> None:
    """GP-UCB proposals (not only the random start) stay in range, on the integer grid,
    in the categorical choices; the log-scaled range is searched in log space."""
    import satpose.tune.sampler as sampler_mod

    fits = []
    real_fit = sampler_mod.fit_gp
    monkeypatch.setattr(sampler_mod, "fit_gp", lambda x, y: fits.append(x.shape) or real_fit(x, y))
    cfg = _cfg(MIXED_SPACE)
    study = optuna.create_study(sampler=make_sampler("gp-ucb", seed=0, **FAST_UCB))
    from satpose.tune.space import suggest

    def objective(trial: optuna.Trial) -> float:
        p = suggest(trial, cfg.space)
        return (math.log10(p["lr"]) + 3.3) ** 2 + (p["depth"] - 5) ** 2 + p["dropout"]

    study.optimize(objective, n_trials=12)
    # Transformed dimension: lr, depth, dropout + 2 one-hot = 5: GP from 6 finished trials.
    assert len(fits) == 12 - 6 and all(s[-1] == 5 for s in fits)
    for t in study.trials:
        assert 1e-5 <= t.params["lr"] <= 1e-2
        assert t.params["depth"] in (1, 3, 5, 7)
        assert 0.0 <= t.params["dropout"] <= 0.5
        assert t.params["d_model"] in (64, 128)
        assert t.distributions["lr"].log
    # The GP phase found the log-scale optimum region (lr near 10^-3.3), which a linear
    # search over [1e-5, 1e-2] would almost never sample.
    best = study.best_trial.params
    assert 1e-4 < best["lr"] < 5e-3 and best["depth"] == 5


def test_seeded_study_is_reproducible() -> None:
    a = _branin_study("gp-ucb", seed=3, n=9, n_startup_trials=5)
    b = _branin_study("gp-ucb", seed=3, n=9, n_startup_trials=5)
    c = _branin_study("gp-ucb", seed=4, n=9, n_startup_trials=5)
    pa, pb, pc = ([t.params for t in s.trials] for s in (a, b, c))
    assert pa == pb
    assert pa != pc


def test_gp_ucb_converges_well_ahead_of_random() -> None:
    opt = synthetic.optimal_value("branin")
    ucb = _branin_study("gp-ucb", seed=0, n=20, n_startup_trials=6).best_value - opt
    rnd = _branin_study("random", seed=0, n=20).best_value - opt
    assert ucb < 0.05, ucb
    assert ucb * 10 < rnd, (ucb, rnd)


def _fitted_1d():
    x = torch.tensor([[0.1], [0.2], [0.25], [0.3], [0.9]], dtype=torch.float64)
    y = -((x - 0.22) ** 2) * 10  # to maximise; peak at 0.22, data dense there, none at 0.5-0.8
    return x, y


@pytest.mark.parametrize("beta", [0.0, 50.0])
def test_ucb_candidate_maximises_mean_plus_sqrt_beta_sigma(beta: float) -> None:
    """The documented convention: the candidate maximises mu + sqrt(beta) * sigma of the
    (maximised, negated) objective; beta=0 exploits, a large beta explores the gap."""
    from satpose.tune.sampler import fit_gp, ucb_candidates

    x, y = _fitted_1d()
    bounds = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    torch.manual_seed(0)
    cand = ucb_candidates(x, y, None, bounds, None, beta=beta)
    torch.manual_seed(0)
    model = fit_gp(x, y)
    grid = torch.linspace(0, 1, 501, dtype=torch.float64).reshape(-1, 1)
    with torch.no_grad():
        post = model.posterior(torch.cat([grid, cand]))
        ucb = (post.mean + math.sqrt(beta) * post.variance.sqrt()).reshape(-1)
    assert ucb[-1] >= ucb[:-1].max() - 1e-3 * abs(float(ucb[:-1].max()))
    if beta == 0.0:
        assert abs(float(cand) - 0.22) < 0.08
    else:
        assert 0.4 < float(cand) < 0.85  # the unexplored gap


def test_ucb_random_start_and_pending_points() -> None:
    from satpose.tune.sampler import ucb_candidates

    bounds = torch.tensor([[-2.0, 10.0], [3.0, 20.0]], dtype=torch.float64)
    x = torch.tensor([[0.0, 15.0], [1.0, 12.0]], dtype=torch.float64)  # 2 < d + 1 = 3
    c = ucb_candidates(x, torch.zeros(2, 1, dtype=torch.float64), None, bounds, None)
    assert c.shape == (1, 2) and torch.all((c >= bounds[0]) & (c <= bounds[1]))
    # With a pending point at the exploit optimum, qUCB proposes elsewhere.
    x, y = _fitted_1d()
    b1 = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    torch.manual_seed(0)
    free = ucb_candidates(x, y, None, b1, None, beta=0.5)
    torch.manual_seed(0)
    busy = ucb_candidates(x, y, None, b1, free, beta=0.5)
    assert abs(float(free) - 0.22) < 0.05 and abs(float(busy) - float(free)) > 0.1


def test_stable_optimum_of_noisy_quadratic() -> None:
    """IV.D.9: the GP posterior-mean optimum lands on the true optimum even where the
    best single (noisy) observation does not."""
    from satpose.tune.posterior import best_observed, fit_study_gp, stable_optimum

    cfg = _cfg({"a": {"low": 0.0, "high": 1.0}, "b": {"low": 0.0, "high": 1.0}})
    rng = np.random.default_rng(0)
    study = optuna.create_study()
    dists = {k: optuna.distributions.FloatDistribution(0.0, 1.0) for k in ("a", "b")}
    for _ in range(40):
        a, b = rng.random(2)
        value = (a - 0.3) ** 2 + (b - 0.7) ** 2 + rng.normal(0, 0.02)
        study.add_trial(
            optuna.create_trial(params={"a": a, "b": b}, distributions=dists, value=value)
        )
    gp = fit_study_gp(study, cfg.space)
    opt = stable_optimum(gp)
    assert abs(opt["params"]["a"] - 0.3) < 0.08 and abs(opt["params"]["b"] - 0.7) < 0.08
    assert abs(opt["predicted_value"]) < 0.03 and opt["n_trials"] == 40
    best = best_observed(study, cfg.space)
    assert best["value"] == min(t.value for t in study.trials)


def test_config_default_errors_and_overrides(tmp_path) -> None:
    cfg = load_tune_config()  # the packaged default: the paper's space
    assert set(cfg.space) == {"lr", "dropout", "depth"} and cfg.space["lr"].log
    assert cfg.sampler.name == "gp-ucb" and cfg.study.log_score
    assert to_overrides({"lr": 1e-4, "depth": 3}, cfg.space) == {
        "optim.lr": 1e-4,
        "model.pose.num_encoder_layers": 3,
    }
    bad = tmp_path / "bad.yaml"
    bad.write_text("space:\n  lr: {key: optim.lr, low: 0, high: 1, log: true}\n")
    with pytest.raises(SatposeError, match=r"bad\.yaml.*low > 0"):
        load_tune_config(bad)
    bad.write_text("space:\n  lr: {key: optim.lr, low: 0.1, high: 1}\nstudy: {trails: 3}\n")
    with pytest.raises(SatposeError, match=r"study\.trails: unknown key"):
        load_tune_config(bad)
    bad.write_text("space:\n  lr: {low: 0.1, high: 1}\n")  # train objective needs keys
    with pytest.raises(SatposeError, match="need a 'key'"):
        load_tune_config(bad)


def test_study_outputs_failures_and_log_score(tmp_path) -> None:
    """A SQLite study: failing trials are recorded with their reason and the study goes
    on to the requested number of finished trials; outputs and study attributes exist."""
    calls = []

    def score(params, run_dir):  # noqa: ANN001
        calls.append(run_dir.name)
        if len(calls) == 3:
            raise RuntimeError("CUDA out of memory (simulated)")
        if len(calls) == 4:
            return float("nan")
        return 1.0 + (params["a"] - 0.3) ** 2 + (params["b"] - 0.6) ** 2

    cfg = _cfg({"a": {"low": 0.0, "high": 1.0}, "b": {"low": 0.0, "high": 1.0}})
    res = run_study(cfg, "s", tmp_path, trials=9, score_fn=score, progress=False)
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 'study.db'}")
    states = [t.state for t in study.trials]
    assert len(study.trials) == 9 and states.count(optuna.trial.TrialState.FAIL) == 2
    reasons = [t.user_attrs.get("fail_reason", "") for t in study.trials]
    assert any(r.startswith("out of memory") for r in reasons)
    assert any("non-finite" in r for r in reasons)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    for t in done:  # optimised on a log scale, the raw score kept beside it
        assert t.value == pytest.approx(math.log(t.user_attrs["score"]))
    assert res["best_observed"]["score"] == pytest.approx(min(t.user_attrs["score"] for t in done))
    assert res["stable_optimum"]["n_trials"] == 7
    assert study.user_attrs["stable_optimum"]["params"].keys() == {"a", "b"}
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["best_observed"]["trial"] == res["best_observed"]["trial"]
    for f in ("trials.csv", "trials.png", "history.png", "posterior_slices.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 10
    # Rerunning with a larger budget resumes: earlier trials kept, 3 new ones.
    before = [(t.number, t.state, t.params) for t in study.trials]
    run_study(cfg, "s", tmp_path, trials=12, score_fn=score, progress=False, report=False)
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert len(study.trials) == 12
    assert [(t.number, t.state, t.params) for t in study.trials[:9]] == before


def test_a_study_leaves_optuna_logging_as_it_found_it(tmp_path) -> None:
    cfg = _cfg({"a": {"low": 0.0, "high": 1.0}})
    optuna.logging.set_verbosity(optuna.logging.INFO)
    try:
        run_study(cfg, "q", tmp_path, trials=2, score_fn=lambda p, _: p["a"] + 1.0,
                  progress=False, report=False)  # fmt: skip
        assert optuna.logging.get_verbosity() == optuna.logging.INFO
    finally:
        optuna.logging.set_verbosity(optuna.logging.WARNING)


def test_cli_errors_and_report_only(tmp_path) -> None:
    """Bad input is a SatposeError naming the file; --trials 0 on an empty study needs no
    dataset and reports that nothing has finished."""
    from typer.testing import CliRunner

    from satpose.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["tune", str(tmp_path / "missing.yaml"), "--study", "s"])
    assert isinstance(res.exception, SatposeError) and "missing.yaml" in str(res.exception)
    out = tmp_path / "study"
    res = runner.invoke(app, ["tune", "default", "--study", "s", "--out", str(out)])
    assert isinstance(res.exception, SatposeError) and "no dataset" in str(res.exception)
    res = runner.invoke(
        app, ["tune", "default", "--study", "s", "--out", str(out), "--trials", "0"]
    )
    assert res.exit_code == 0 and "no finished trials" in res.output
    assert json.loads((out / "results.json").read_text())["best_observed"] is None
    res = runner.invoke(
        app, ["tune", "default", "--study", "s", "--out", str(out), "--storage", "nowhere"]
    )
    assert isinstance(res.exception, SatposeError) and "nowhere" in str(res.exception)
