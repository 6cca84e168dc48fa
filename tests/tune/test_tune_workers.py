"""Tuning workers as real processes: two workers on one PostgreSQL study with one killed
mid-trial, and SQLite / journal studies resumed after a kill.

The PostgreSQL test needs SATPOSE_TEST_POSTGRES_URL (scripts/test.sh starts a server with
scripts/start_postgres.sh); it is skipped without one, except under CI, where a missing
server is a failure."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml

from satpose.tune import run_study
from satpose.tune.config import TuneConfig
from satpose.tune.study import open_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)
REPO = Path(__file__).resolve().parents[1]
COMPLETE, FAIL, RUNNING, WAITING = (
    optuna.trial.TrialState.COMPLETE,
    optuna.trial.TrialState.FAIL,
    optuna.trial.TrialState.RUNNING,
    optuna.trial.TrialState.WAITING,
)


def _config(tmp_path: Path, sampler: str, sleep_s: float, **sampler_options) -> Path:
    cfg = {
        "space": {"a": {"low": 0.0, "high": 1.0}, "b": {"low": 0.0, "high": 1.0}},
        "objective": {
            "kind": "python",
            "target": "satpose.tune.synthetic:quadratic",
            "kwargs": {"sleep_s": sleep_s},
        },
        "sampler": {"name": sampler, "seed": 0, "options": sampler_options},
        "study": {"heartbeat_interval": 1, "grace_period": 3, "max_retry": 2, "poll_seconds": 0.5},
    }
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _worker(cfg: Path, study: str, storage: str, trials: int, out: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    cmd = [sys.executable, "-m", "satpose", "tune", str(cfg), "--study", study]
    cmd += ["--storage", storage, "--trials", str(trials), "--out", str(out)]
    cmd += ["--no-progress", "--no-report"]
    log = (out.parent / f"{out.name}.log").open("w")
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)


def _load(cfg_path: Path, study: str, storage: str) -> optuna.Study:
    cfg = TuneConfig.model_validate(yaml.safe_load(cfg_path.read_text()))
    return optuna.load_study(study_name=study, storage=open_storage(storage, cfg.study))


def _wait_for(cond, timeout: float, what: str) -> None:  # noqa: ANN001
    t0 = time.time()
    while not cond():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.3)


def _trials(cfg: Path, study: str, storage: str) -> list:
    try:
        return _load(cfg, study, storage).get_trials()
    except KeyError:  # the study does not exist yet
        return []


def _running_trial_of(pid: int, cfg: Path, study: str, storage: str):  # noqa: ANN202
    """The trial that worker ``pid`` is evaluating (parameters chosen), if any, and
    only if it started less than 1 s ago: part of its evaluation is still to come, so
    a kill sent now lands in it even on a loaded machine."""
    from datetime import datetime

    for t in _trials(cfg, study, storage):
        if (
            t.state == RUNNING
            and t.user_attrs.get("worker", "").endswith(f":{pid}")
            and len(t.params) == 2
            and (datetime.now() - t.datetime_start).total_seconds() < 1.0
        ):
            return t
    return None


def _wait_for_running(pid: int, cfg: Path, study: str, storage: str, min_complete: int):  # noqa: ANN202
    """Wait until ``min_complete`` trials are complete and worker ``pid`` is evaluating
    one; return that trial."""
    found = []

    def ready() -> bool:
        trials = _trials(cfg, study, storage)
        if sum(t.state == COMPLETE for t in trials) < min_complete:
            return False
        t = _running_trial_of(pid, cfg, study, storage)
        found[:] = [t] if t is not None else []
        return bool(found)

    _wait_for(ready, timeout=180, what=f"worker {pid} evaluating a trial")
    return found[0]


def _check_finished_exactly_once(trials: list, n: int, killed: int | None) -> None:
    """n complete trials, each logical trial completed once, no duplicate parameters, no
    trial left running or waiting; the killed trial failed and was re-run by a retry."""
    done = [t for t in trials if t.state == COMPLETE]
    assert len(done) == n, [(t.number, t.state.name) for t in trials]
    keys = [tuple(sorted(t.params.items())) for t in done]
    assert len(set(keys)) == n, "duplicate parameters"
    assert not [t for t in trials if t.state in (RUNNING, WAITING)]
    if killed is not None:
        dead = next(t for t in trials if t.number == killed)
        assert dead.state == FAIL
        retries = [t for t in done if t.system_attrs.get("failed_trial") == killed]
        assert len(retries) == 1 and retries[0].params == dead.params


def _postgres_url() -> str:
    url = os.environ.get("SATPOSE_TEST_POSTGRES_URL")
    if not url:
        if os.environ.get("CI"):
            pytest.fail("CI: SATPOSE_TEST_POSTGRES_URL is unset (scripts/start_postgres.sh)")
        pytest.skip("no PostgreSQL server (set SATPOSE_TEST_POSTGRES_URL)")
    return url


@pytest.mark.slow
def test_two_workers_on_postgres_one_killed_mid_trial(tmp_path: Path) -> None:
    url = _postgres_url()
    study = f"w{os.getpid()}_{time.time_ns()}"
    n = 8
    # The random sampler keeps the workers light (no torch import); GP-UCB's handling of
    # other workers' running trials is tested in test_tune.py.
    cfg = _config(tmp_path, "random", sleep_s=1.5)
    a = _worker(cfg, study, url, n, tmp_path / "a")
    b = _worker(cfg, study, url, n, tmp_path / "b")
    try:
        # Kill worker a mid-trial once the study is under way.
        victim = _wait_for_running(a.pid, cfg, study, url, min_complete=3)
        a.send_signal(signal.SIGKILL)
        a.wait(10)
        assert b.wait(180) == 0, (tmp_path / "b.log").read_text()[-2000:]
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
    trials = _trials(cfg, study, url)
    _check_finished_exactly_once(trials, n, killed=victim.number)
    workers = {t.user_attrs["worker"] for t in trials if t.state == COMPLETE}
    assert len(workers) == 2  # both workers did real work


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_resume_after_kill_keeps_finished_trials(tmp_path: Path, backend: str) -> None:
    storage = (
        f"sqlite:///{tmp_path / 'study.db'}"
        if backend == "sqlite"
        else f"journal:{tmp_path / 'j.log'}"
    )
    n = 6
    cfg = _config(tmp_path, "random", sleep_s=1.5)
    w = _worker(cfg, "s", storage, n, tmp_path / "w")
    try:
        victim = _wait_for_running(w.pid, cfg, "s", storage, min_complete=2)
        w.send_signal(signal.SIGKILL)
        w.wait(10)
    finally:
        if w.poll() is None:
            w.kill()
    done = [t for t in _trials(cfg, "s", storage) if t.state == COMPLETE]
    before = [(t.number, t.params, t.value) for t in done]
    # Resume in this process with the same settings (the CLI's code path).
    tcfg = TuneConfig.model_validate(yaml.safe_load(cfg.read_text()))
    run_study(tcfg, "s", tmp_path / "w", storage=storage, trials=n, progress=False, report=False)
    trials = _trials(cfg, "s", storage)
    _check_finished_exactly_once(trials, n, killed=victim.number)
    after = {t.number: (t.number, t.params, t.value) for t in trials}
    assert [after[num] for num, _, _ in before] == before
