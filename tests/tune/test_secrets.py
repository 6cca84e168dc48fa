"""No credentials in output: a password planted in a storage URL appears in no message,
log line, saved file or stored study attribute; URLs are shown as
``postgresql://user:***@host/db``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from satpose.redact import mask_url, redact

REPO = Path(__file__).resolve().parents[2]
PLANTED = "Pl4nted-s3cret"


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("postgresql://tuner:pw@db-host/satpose", "postgresql://tuner:***@db-host/satpose"),
        ("postgresql+psycopg2://u:p@ss@h:5432/d", "postgresql+psycopg2://u:***@h:5432/d"),
        ("postgresql://u@h/d?password=pw&sslmode=require", "postgresql://u@h/d?password=***&sslmode=require"),
        ("postgresql://tuner@db-host/satpose", "postgresql://tuner@db-host/satpose"),
        ("sqlite:////tmp/study.db", "sqlite:////tmp/study.db"),
        ("journal:runs/t.log", "journal:runs/t.log"),
    ],
)  # fmt: skip
def test_mask_url(url, shown):
    assert mask_url(url) == shown


def test_redact_masks_urls_inside_text_and_a_urls_bare_password():
    line = "satpose tune t.yaml --storage mysql://a:hunter2@h/d --out x"
    assert redact(line) == "satpose tune t.yaml --storage mysql://a:***@h/d --out x"
    why = 'FATAL: password "hunter2" rejected'
    assert redact(why, "mysql://a:hunter2@h/d") == 'FATAL: password "***" rejected'


def _config(tmp_path: Path) -> Path:
    cfg = {
        "space": {"a": {"low": 0.0, "high": 1.0}, "b": {"low": 0.0, "high": 1.0}},
        "objective": {"kind": "python", "target": "satpose.tune.synthetic:quadratic"},
        "sampler": {"name": "random", "seed": 0},
        "study": {"trials": 3, "heartbeat_interval": 1, "grace_period": 3},
    }
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _tune(
    tmp_path: Path, storage: str, *extra: str, study: str = "s"
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "satpose", "tune", str(_config(tmp_path)), "--study", study]
    cmd += ["--storage", storage, "--out", str(tmp_path / "out"), "--no-progress", *extra]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)


def _files_holding(root: Path, secret: str) -> list[Path]:
    return [p for p in root.rglob("*") if p.is_file() and secret.encode() in p.read_bytes()]


def test_unreachable_storage_message_masks_the_password(tmp_path):
    url = f"postgresql://tuner:{PLANTED}@127.0.0.1:1/satpose"  # port 1: refused at once
    proc = _tune(tmp_path, url)
    assert proc.returncode == 2
    assert "postgresql://tuner:***@127.0.0.1:1/satpose: cannot open storage" in proc.stderr
    assert PLANTED not in proc.stdout + proc.stderr
    assert not _files_holding(tmp_path / "out", PLANTED)
    bad = _tune(tmp_path, f"postgresql:/tuner:{PLANTED}@host")  # not a URL at all
    assert bad.returncode == 2 and "postgresql:/tuner:***@host: not a storage URL" in bad.stderr
    assert PLANTED not in bad.stdout + bad.stderr


def test_lock_records_mask_the_command_line(tmp_path, monkeypatch):
    from satpose.locks import LOCK_DIR, folder_lock

    argv = ["satpose", "tune", "t.yaml", "--storage", f"postgresql://u:{PLANTED}@h/d"]
    monkeypatch.setattr(sys, "argv", argv)
    with folder_lock(tmp_path / "run", "training into", part="train"):
        rec = json.loads((tmp_path / "run" / LOCK_DIR / "train.json").read_text())
    assert PLANTED not in json.dumps(rec) and "postgresql://u:***@h/d" in rec["command"]


def test_a_whole_study_on_postgres_keeps_the_password_out_of_everything(tmp_path):
    url = os.environ.get("SATPOSE_TEST_POSTGRES_URL")
    if not url:
        if os.environ.get("CI"):
            pytest.fail("CI: SATPOSE_TEST_POSTGRES_URL is unset (scripts/start_postgres.sh)")
        pytest.skip("no PostgreSQL server (set SATPOSE_TEST_POSTGRES_URL)")
    scheme, rest = url.split("://", 1)
    user, host = rest.split("@", 1)
    planted = f"{scheme}://{user}:{PLANTED}@{host}"  # the test server trusts any password
    study = f"secret{os.getpid()}_{time.time_ns()}"
    proc = _tune(tmp_path, planted, study=study)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert PLANTED not in proc.stdout + proc.stderr
    assert (tmp_path / "out" / "results.json").is_file()
    assert not _files_holding(tmp_path / "out", PLANTED)
    import optuna

    from satpose.tune.config import StudyConfig
    from satpose.tune.study import open_storage

    loaded = optuna.load_study(study_name=study, storage=open_storage(url, StudyConfig()))
    stored = [loaded.user_attrs]
    stored += [a for t in loaded.get_trials() for a in (t.user_attrs, t.system_attrs)]
    assert len(loaded.get_trials()) == 3 and PLANTED not in json.dumps(stored, default=str)
