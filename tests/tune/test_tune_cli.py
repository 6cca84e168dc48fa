"""`satpose tune` before and around its trials: the checks that come before any trial,
the worst-case duration line, failed trials, outputs that need more trials, and the
config written out. Training is replaced by a stand-in (no network is trained)."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from types import SimpleNamespace

import optuna
import pytest
import yaml
from typer.testing import CliRunner

from satpose.errors import SatposeError

optuna.logging.set_verbosity(optuna.logging.WARNING)

SPACE = {
    "lr": {"key": "optim.lr", "type": "float", "low": 1e-4, "high": 1e-2, "log": True},
    "dropout": {"key": "model.pose.dropout", "type": "float", "low": 0.0, "high": 0.3},
    "depth": {"key": "model.pose.num_encoder_layers", "type": "int", "low": 1, "high": 3},
}


def _write(tmp_path: Path, space: dict | None = None, name: str = "tune.yaml", **objective) -> Path:
    cfg = {
        "space": space if space is not None else SPACE,
        "objective": {"kind": "train", "preset": "quick", **objective},
        "sampler": {"name": "random", "seed": 0},
        "study": {"trials": 2, "heartbeat_interval": 1, "grace_period": 3},
    }
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg))
    return path


def _tune(*args: str | Path | int):  # noqa: ANN202
    from satpose.cli import app

    return CliRunner().invoke(app, ["tune", *map(str, args), "--no-progress"])


@pytest.fixture
def fake_training(monkeypatch):
    """``train`` replaced: the score comes from ``plan`` (a number, NaN, or an exception
    to raise), one entry per call; the calls' ``minutes`` are recorded."""
    import satpose.training.api
    import satpose.training.runtime

    state = SimpleNamespace(plan=[], minutes=[])

    def train(data, run_dir, cfg, *, minutes=None, **_):  # noqa: ANN001, ANN202
        state.minutes.append(minutes)
        outcome = state.plan.pop(0) if state.plan else cfg.optim.lr * 100 + 0.5
        if isinstance(outcome, Exception):
            raise outcome
        return SimpleNamespace(best_score=outcome)

    monkeypatch.setattr(satpose.training.api, "train", train)
    monkeypatch.setattr(satpose.training.runtime, "configure_process", lambda cfg: None)
    return state


def test_unknown_space_key_is_an_error_before_any_trial(tmp_path, fake_training) -> None:
    space = {**SPACE, "lr": {**SPACE["lr"], "key": "optim.lrr"}}
    out = tmp_path / "runs" / "study"
    res = _tune(_write(tmp_path, space), "--study", "s", "--data", tmp_path, "--out", out)
    assert isinstance(res.exception, SatposeError)
    msg = str(res.exception)
    assert "\n" not in msg and "space.lr" in msg and "'optim.lrr'" in msg
    assert "no 'lrr' in 'optim'" in msg
    assert fake_training.minutes == []  # no trial started
    assert not (tmp_path / "runs").exists()
    nested = {**SPACE, "depth": {**SPACE["depth"], "key": "model.pose.dropout.depth"}}
    with pytest.raises(SatposeError, match=r"space\.depth: .*'model\.pose\.dropout' is not"):
        from satpose.tune import run_study
        from satpose.tune.config import load_tune_config

        run_study(load_tune_config(_write(tmp_path, nested)), "s", out, data=tmp_path)
    assert not out.parent.exists()


@pytest.mark.parametrize(
    ("bounds", "expected"),
    [
        ({"low": 0.5, "high": 0.1}, "space.dropout: low (0.5) > high (0.1)"),
        ({"low": 0.0, "high": 0.3, "log": True}, "space.dropout: log: true needs low > 0"),
        ({"low": -2.0, "high": -1.0, "log": True}, "space.dropout: log: true needs low > 0"),
    ],
)
def test_bad_bounds_are_one_line_errors_naming_the_key(tmp_path, bounds, expected) -> None:
    space = {**SPACE, "dropout": {"key": "model.pose.dropout", "type": "float", **bounds}}
    out = tmp_path / "study"
    res = _tune(_write(tmp_path, space), "--study", "s", "--data", tmp_path, "--out", out)
    assert isinstance(res.exception, SatposeError)
    msg = str(res.exception)
    assert "\n" not in msg and expected in msg and "Value error" not in msg, msg
    assert not out.exists()


def test_crashed_and_nan_trials_fail_with_a_reason_and_the_study_goes_on(
    tmp_path, fake_training
) -> None:
    """Each failed trial is recorded with its reason and the study reaches its trials;
    a SatposeError's failure is one line (Optuna's traceback of it is held back), a
    crash keeps its traceback."""
    diverged = SatposeError("run: training produced no finite validation SPEED score")
    fake_training.plan = [0.7, RuntimeError("CUDA error: device-side assert"), math.nan, diverged]
    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append
    optuna_log = logging.getLogger("optuna.study._optimize")
    optuna_log.addHandler(handler)
    out = tmp_path / "study"
    args = ("--study", "s", "--data", tmp_path, "--out", out, "--trials", 6)
    try:
        res = _tune(_write(tmp_path), *args)
    finally:
        optuna_log.removeHandler(handler)
    assert res.exit_code == 0, res.output
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{out / 'study.db'}")
    states = [t.state.name for t in study.trials]
    assert states == ["COMPLETE", "FAIL", "FAIL", "FAIL", "COMPLETE", "COMPLETE"]
    reasons = [t.user_attrs.get("fail_reason") for t in study.trials]
    assert reasons[1] == "RuntimeError: CUDA error: device-side assert"
    assert reasons[2] == "non-finite score nan"
    assert reasons[3] == f"SatposeError: {diverged}"
    assert "trial 1: " in res.output and "-> failed (RuntimeError: CUDA error" in res.output
    assert "-> failed (non-finite score nan)" in res.output
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 7 and "non-finite score nan" in rows[3]
    logged = [(r.getMessage().split(" failed")[0], r.exc_info) for r in records]
    assert [m for m, _ in logged] == ["Trial 1"]  # the crash only, with its traceback
    assert isinstance(logged[0][1][1], RuntimeError)


def test_an_early_failure_leaves_no_study_folder(tmp_path) -> None:
    cfg = _write(tmp_path)
    out = tmp_path / "a" / "b" / "study"
    for config, extra in [
        (cfg, ["--data", tmp_path / "nowhere"]),  # after the study was opened
        (cfg, ["--data", tmp_path, "--storage", "nowhere"]),
        (_write(tmp_path, name="bad.yaml", preset="nope"), ["--data", tmp_path]),
    ]:
        res = _tune(config, "--study", "s", "--out", out, *extra)
        assert isinstance(res.exception, SatposeError), (extra, res.output)
        assert not (tmp_path / "a").exists(), extra
    # a folder that was there before is left as it was
    out.mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    res = _tune(cfg, "--study", "s", "--out", out, "--data", tmp_path / "nowhere")
    assert isinstance(res.exception, SatposeError)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "study.db"]


def test_worst_case_duration_is_printed_before_the_first_trial(tmp_path, fake_training) -> None:
    out = tmp_path / "study"
    args = ("--study", "s", "--data", tmp_path, "--out", out, "--trials", "3")
    res = _tune(_write(tmp_path), *args, "--trial-minutes", "7")
    assert res.exit_code == 0, res.output
    line = "worst case: 3 trials x 7 min = 21 min of training, plus each trial's set-up"
    assert line in res.output
    assert res.output.index("worst case") < res.output.index("trial 0:")
    assert fake_training.minutes == [7.0, 7.0, 7.0]  # --trial-minutes reached training
    saved = yaml.safe_load((out / "tune_config.yaml").read_text())
    assert saved["objective"]["minutes"] == 7.0 and saved["study"]["trials"] == 3
    # resumed: the measured overrun of the finished trials is added
    res = _tune(_write(tmp_path), *args[:-1], "5", "--trial-minutes", "7")
    assert "worst case: 2 trials x 7 min = 14 min of training, plus up to 0 s a trial" in (
        res.output
    )
    assert "(measured over 3 finished trials): 14 min with one worker" in res.output
    # the packaged default, unchanged: 30 trials of 20 minutes
    res = _tune(
        "default", "--study", "d", "--data", tmp_path, "--out", tmp_path / "d", "--trials", "1"
    )
    assert "worst case: 1 trial x 20 min = 20 min of training" in res.output


def test_worst_case_text() -> None:
    from satpose.config import load_preset
    from satpose.tune.budget import worst_case
    from satpose.tune.config import TuneConfig, load_tune_config

    cfg, base = load_tune_config(), load_preset("quick")
    assert worst_case(cfg, base, 30, []).startswith(
        "worst case: 30 trials x 20 min = 10 h of training"
    )
    line = worst_case(cfg, base, 4, [1250.0, 1300.0])  # 100 s over the 20 minutes at most
    assert "plus up to 1 min 40 s a trial" in line and ": 1 h 27 min with one worker" in line
    uncapped = TuneConfig.model_validate({"space": SPACE, "objective": {"kind": "train"}})
    runtime = base.runtime.model_copy(update={"minutes": None})
    base_no_cap = base.model_copy(update={"runtime": runtime})
    assert worst_case(uncapped, base, 2, []).startswith("worst case: 2 trials x 15 min")
    assert "unbounded" in worst_case(uncapped, base_no_cap, 2, [])
    python = TuneConfig.model_validate(
        {"space": {"a": {"low": 0, "high": 1}}, "objective": {"kind": "python", "target": "m:f"}}
    )
    assert "not known" in worst_case(python, None, 3, [])


def test_outputs_that_need_more_trials_say_so(tmp_path, fake_training) -> None:
    out = tmp_path / "study"
    res = _tune(_write(tmp_path), "--study", "s", "--data", tmp_path, "--out", out)
    assert res.exit_code == 0, res.output
    why = "needs >= 4 complete trials, have 2"  # 3 dimensions + 1
    assert f"not computed: stable optimum, posterior_slices.png ({why})" in res.output
    results = json.loads((out / "results.json").read_text())
    assert results["stable_optimum"] is None
    assert results["not_computed"] == {"stable_optimum": why, "posterior_slices.png": why}
    assert not (out / "posterior_slices.png").exists()
    res = _tune(_write(tmp_path), "--study", "s", "--data", tmp_path, "--out", out, "--trials", 5)
    results = json.loads((out / "results.json").read_text())
    assert results["not_computed"] == {} and results["stable_optimum"]["n_trials"] == 5
    assert (out / "posterior_slices.png").exists() and "not computed" not in res.output


def test_print_config_and_rerun_from_the_saved_config(tmp_path, fake_training) -> None:
    from satpose.tune.config import DEFAULT_CONFIG, load_tune_config

    res = _tune("default", "--print-config")  # no --study needed
    assert res.exit_code == 0 and res.output == DEFAULT_CONFIG.read_text()
    (tmp_path / "tune.yaml").write_text(res.output)
    assert load_tune_config(tmp_path / "tune.yaml") == load_tune_config()
    res = _tune("default", "--data", tmp_path)
    assert isinstance(res.exception, SatposeError) and "--study" in str(res.exception)
    out = tmp_path / "study"
    args = ("--study", "s", "--data", tmp_path, "--out", out, "--seed", 3, "--sampler", "tpe")
    res = _tune(_write(tmp_path), *args)
    assert res.exit_code == 0, res.output
    saved = load_tune_config(out / "tune_config.yaml")
    assert saved.objective.data == tmp_path and saved.sampler.seed == 3
    assert saved.sampler.name == "tpe" and saved.space == load_tune_config(_write(tmp_path)).space
    again = _tune(out / "tune_config.yaml", "--study", "s2", "--out", tmp_path / "again")
    assert again.exit_code == 0, again.output
    first, second = (
        optuna.load_study(study_name=n, storage=f"sqlite:///{d / 'study.db'}")
        for n, d in (("s", out), ("s2", tmp_path / "again"))
    )
    assert [t.params for t in first.trials] == [t.params for t in second.trials]
    res = _tune(_write(tmp_path), "--study", "x", "--trial-minutes", "0")
    assert isinstance(res.exception, SatposeError) and "above 0" in str(res.exception)


def test_the_packaged_transformer_study_resolves_and_its_sampler_can_switch() -> None:
    """`satpose tune transformer`: its trials' training config resolves (every space key
    a training-config key); --sampler keeps n_startup_trials alone (random: nothing)."""
    from satpose.tune import load_tune_config
    from satpose.tune.config import PACKAGED, with_options
    from satpose.tune.objective import check_space

    cfg = load_tune_config(PACKAGED["transformer"])
    base = check_space(cfg)
    assert base.optim.reinit == ["transformer"] and base.model.pose.heads == ("transformer",)
    assert base.optim.freeze == ["backbone"] and base.weights == "tango-quick"
    assert cfg.sampler.options == {"beta": 2.0, "n_startup_trials": 10}
    assert with_options(cfg, sampler="tpe").sampler.options == {"n_startup_trials": 10}
    assert with_options(cfg, sampler="random").sampler.options == {}
    assert with_options(cfg, sampler="gp-ucb").sampler == cfg.sampler
    res = _tune("transformer", "--print-config")
    assert res.exit_code == 0 and res.output == PACKAGED["transformer"].read_text()


def test_a_baseline_names_the_space_and_with_steps_sets_the_schedule(tmp_path) -> None:
    from satpose.tune import load_tune_config
    from satpose.tune.config import PACKAGED
    from satpose.tune.objective import with_steps

    path = _write(tmp_path)
    cfg = yaml.safe_load(path.read_text())
    cfg["baseline"] = {"lr": 1e-3, "dropout": 0.0}  # no depth
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(SatposeError, match=r"baseline: needs exactly the space's keys"):
        load_tune_config(path)
    obj = load_tune_config(PACKAGED["transformer"]).objective
    longer = with_steps(obj, 1500)
    assert longer.overrides["optim.steps"] == 1500 == longer.overrides["runtime.val_every_steps"]
    assert obj.overrides["optim.steps"] == 200  # the study's own is left as it was
    rest = {
        k: v
        for k, v in longer.overrides.items()
        if k not in ("optim.steps", "runtime.val_every_steps")
    }
    assert (
        rest == {k: v for k, v in obj.overrides.items() if k in rest}
        and len(rest) == len(obj.overrides) - 2
    )
