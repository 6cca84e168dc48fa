"""A worker killed between creating a trial and its first heartbeat (found by
bench/bench_faults.py): the trial goes stale after the grace period like any other,
instead of staying running for ever and keeping the resumed study waiting."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml

from satpose.tune.config import TuneConfig
from satpose.tune.study import WORKER, open_storage

REPO = Path(__file__).resolve().parents[2]
CFG = {
    "space": {"a": {"low": 0.0, "high": 1.0}},
    "objective": {"kind": "python", "target": "satpose.tune.synthetic:quadratic"},
    "sampler": {"name": "random", "seed": 0},
    "study": {"trials": 3, "heartbeat_interval": 1, "grace_period": 1, "poll_seconds": 0.2},
}


@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_a_trial_orphaned_before_its_first_heartbeat_is_retried(tmp_path, backend):
    cfg_file = tmp_path / "tune.yaml"
    cfg_file.write_text(yaml.safe_dump(CFG))
    cfg = TuneConfig.model_validate(CFG)
    url = f"sqlite:///{tmp_path / 's.db'}" if backend == "sqlite" else f"journal:{tmp_path / 'j'}"
    storage = open_storage(url, cfg.study)
    study = optuna.create_study(study_name="s", storage=storage)
    orphan = storage.create_new_trial(study._study_id)  # running, no heartbeat, no worker
    time.sleep(1.5)  # older than the grace period
    cmd = [sys.executable, "-m", "satpose", "tune", str(cfg_file), "--study", "s"]
    cmd += ["--storage", url, "--out", str(tmp_path / "out"), "--no-progress", "--no-report"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    trials = optuna.load_study(study_name="s", storage=open_storage(url, cfg.study)).get_trials()
    states = {t._trial_id: t.state for t in trials}
    assert states[orphan] == optuna.trial.TrialState.FAIL
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 3 and all(WORKER in t.user_attrs for t in complete)
