"""Studies and workers: storage by URL, per-worker seeds, heartbeats, resume, trial budget.

One command for every scale; every worker runs the same one:

- ``sqlite:///RUN/study.db`` (the default, one process),
- ``journal:PATH`` an Optuna journal file, several processes on one machine,
- any other SQLAlchemy URL, e.g. ``postgresql://user@host/db``, many machines (the
  password from ``PGPASSWORD`` or a ``~/.pgpass`` file rather than the URL; a password
  in the URL is masked in every message, ``postgresql://user:***@host/db``).

Running trials send heartbeats; a trial whose worker died (no heartbeat for
``grace_period`` seconds) is marked failed and re-queued with the same parameters
(Optuna's ``RetryHeartbeatStaleTrialCallback``), and another worker picks it up. The
budget counts *finished* trials of the study, so workers that find no trial left to
start wait for the others' last trials (or for them to go stale) and then stop, and an
interrupted study resumes where it stopped.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import optuna
from optuna.samplers import BaseSampler
from optuna.storages import (
    BaseStorage,
    JournalStorage,
    RDBStorage,
    RetryHeartbeatStaleTrialCallback,
)
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.storages.journal import JournalFileBackend
from optuna.trial import FrozenTrial, TrialState

from satpose.errors import SatposeError
from satpose.redact import mask_url, redact
from satpose.tune.config import StudyConfig, TuneConfig
from satpose.tune.objective import ScoreFn
from satpose.tune.space import suggest

FAIL_REASON = "fail_reason"  # user attr: why a trial failed
INTERRUPTED = "interrupted"  # fail reason of a Ctrl-C'd trial: not counted, not retried
SURPLUS = "surplus"  # user attr of a trial pruned because the budget was already full
WORKER = "worker"  # user attr: host:pid of the worker that ran the trial
SCORE = "score"  # user attr: the raw score (the trial value may be its log)
HEARTBEAT = "satpose:heartbeat"  # system attr: last heartbeat of a journal-stored trial


def default_storage_url(out: Path) -> str:
    """The embedded SQLite file of a study folder."""
    return f"sqlite:///{(Path(out) / 'study.db').resolve()}"


class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
    """Optuna's journal storage with heartbeats (it has none of its own): the heartbeat is
    a trial system attribute, a few bytes appended to the journal per interval."""

    def __init__(self, path: Path, cfg: StudyConfig, callback: Any) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        super().__init__(JournalFileBackend(str(path)))
        self._interval = cfg.heartbeat_interval
        self._grace = cfg.grace_period
        self._callback = callback

    def record_heartbeat(self, trial_id: int) -> None:
        self.set_trial_system_attr(trial_id, HEARTBEAT, time.time())

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = time.time()
        stale = []
        for t in self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
            started = t.datetime_start.timestamp() if t.datetime_start else now
            last = max(float(t.system_attrs.get(HEARTBEAT, 0.0)), started)
            if now - last > self._grace:
                stale.append(t._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int | None:
        return self._interval

    def get_heartbeat_stale_trial_callback(self) -> Any:
        return self._callback


class HeartbeatRDBStorage(RDBStorage):
    """Optuna's RDB storage, where a trial whose worker died before its first heartbeat
    also goes stale: Optuna skips a running trial without a heartbeat, which would then
    stay running for ever and keep the other workers waiting for it."""

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        stale = super()._get_stale_trial_ids(study_id)
        grace = self.grace_period or 2 * (self.heartbeat_interval or 1)
        return stale + _never_started(self, study_id, grace, set(stale))


def _never_started(storage: BaseStorage, study_id: int, grace: float, skip: set[int]) -> list[int]:
    """Running trials that never reached the objective (no :data:`WORKER` attribute, set
    at its first line, just after the heartbeat thread starts) though they were
    created more than ``grace`` seconds ago: their worker died first."""
    from datetime import datetime, timedelta

    now = datetime.now()
    return [
        t._trial_id
        for t in storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,))
        if t._trial_id not in skip
        and WORKER not in t.user_attrs
        and t.datetime_start is not None
        and now - t.datetime_start > timedelta(seconds=grace)
    ]


def _with_installed_driver(url: str) -> str:
    """``postgresql://`` means psycopg (3) to SQLAlchemy 2.1; satpose's ``postgres`` extra
    installs psycopg2, so use it when psycopg is missing."""
    from importlib.util import find_spec

    pg = url.startswith(("postgresql://", "postgres://"))
    if pg and find_spec("psycopg") is None and find_spec("psycopg2") is not None:
        return "postgresql+psycopg2://" + url.split("://", 1)[1]
    return url


def open_storage(url: str, cfg: StudyConfig) -> BaseStorage:
    """The Optuna storage of a URL, with heartbeats and retry of stale trials. Errors
    show the URL with its password masked."""
    shown = mask_url(url)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        callback = RetryHeartbeatStaleTrialCallback(max_retry=cfg.max_retry)
        if url.startswith("journal:"):
            path = url.removeprefix("journal:")
            path = path.removeprefix("//") if path.startswith("///") else path
            if not path:
                raise SatposeError(f"{shown}: journal URL needs a file, e.g. journal:runs/t.log")
            return HeartbeatJournalStorage(Path(path), cfg, callback)
        if "://" not in url:
            raise SatposeError(
                f"{shown}: not a storage URL (sqlite:///FILE, journal:FILE, postgresql://...)"
            )
        url = _with_installed_driver(url)
        engine_kwargs: dict[str, Any] = {}
        if url.startswith("sqlite:///"):
            Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
            engine_kwargs = {"connect_args": {"timeout": 60}}  # the heartbeat thread writes too
        try:
            return HeartbeatRDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=cfg.heartbeat_interval,
                grace_period=cfg.grace_period,
                heartbeat_stale_trial_callback=callback,
            )
        except Exception as e:  # noqa: BLE001 - SQLAlchemy / driver errors vary by backend
            why = redact(f"{type(e).__name__}: {e}", url)  # a driver may quote the URL
            raise SatposeError(f"{shown}: cannot open storage ({why})") from None


class WorkerSampler(BaseSampler):
    """A sampler built at this worker's first trial, seeded from (seed, trial number).

    Trial numbers are unique within a study, so concurrent workers and a resumed worker
    all get different seeds, while a fresh one-process study stays reproducible.
    """

    def __init__(self, factory: Callable[[int | None], BaseSampler], seed: int | None) -> None:
        self._factory = factory
        self._seed = seed
        self._inner: BaseSampler | None = None

    def _sampler(self) -> BaseSampler:
        if self._inner is None:
            raise RuntimeError("WorkerSampler used before its first trial")
        return self._inner

    def before_trial(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if self._inner is None:
            seed = None if self._seed is None else (self._seed * 1_000_003 + trial.number) % 2**31
            self._inner = self._factory(seed)
        self._inner.before_trial(study, trial)

    def infer_relative_search_space(self, study, trial):  # noqa: ANN001, ANN201
        return self._sampler().infer_relative_search_space(study, trial)

    def sample_relative(self, study, trial, search_space):  # noqa: ANN001, ANN201
        return self._sampler().sample_relative(study, trial, search_space)

    def sample_independent(self, study, trial, param_name, param_distribution):  # noqa: ANN001, ANN201
        return self._sampler().sample_independent(study, trial, param_name, param_distribution)

    def after_trial(self, study, trial, state, values):  # noqa: ANN001, ANN201
        self._sampler().after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        if self._inner is not None:
            self._inner.reseed_rng()


def _make_worker_sampler(cfg: TuneConfig, seed: int | None) -> BaseSampler:
    from satpose.tune.sampler import make_sampler

    return WorkerSampler(lambda s: make_sampler(cfg.sampler.name, s, **cfg.sampler.options), seed)


def retries(trials: list[FrozenTrial]) -> dict[int, int]:
    """Each stale trial that was re-queued, by number, and the number of the trial that
    re-ran it (the last entry of Optuna's ``retry_history``, which names the trial
    retried directly; ``failed_trial`` names the first of a chain)."""
    return {
        t.system_attrs["retry_history"][-1]: t.number
        for t in trials
        if t.system_attrs.get("retry_history")
    }


def progress(trials: list[FrozenTrial], before: int | None = None) -> tuple[int, int, int]:
    """(finished, running, waiting) logical trials, optionally only those numbered below
    ``before``. A stale trial that was re-queued, a surplus trial and an interrupted one
    do not count: the re-queued copy, or a new trial, takes their place."""
    retried = retries(trials)
    finished = running = waiting = 0
    for t in trials:
        if before is not None and t.number >= before:
            continue
        if t.user_attrs.get(SURPLUS):
            continue
        if t.state == TrialState.FAIL and (
            t.number in retried or t.user_attrs.get(FAIL_REASON) == INTERRUPTED
        ):
            continue
        if t.state == TrialState.RUNNING:
            running += 1
        elif t.state == TrialState.WAITING:
            waiting += 1
        else:
            finished += 1
    return finished, running, waiting


def _describe(params: dict[str, Any]) -> str:
    return ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items()
    )


def make_objective(
    cfg: TuneConfig, score_fn: ScoreFn, out: Path, n_trials: int
) -> Callable[[optuna.Trial], float]:
    """The Optuna objective: budget check, suggestion, score, log transform, failure reason."""

    def objective(trial: optuna.Trial) -> float:
        trials = trial.study.get_trials(deepcopy=False)
        me = next(t for t in trials if t.number == trial.number)
        retry_of = me.system_attrs.get("failed_trial")
        if retry_of is None:
            f, r, w = progress(trials, before=trial.number)
            if f + r + w >= n_trials:  # another worker took the last trial first
                trial.set_user_attr(SURPLUS, True)
                raise optuna.TrialPruned("trial budget already reached")
        trial.set_user_attr(WORKER, f"{socket.gethostname()}:{os.getpid()}")
        params = suggest(trial, cfg.space)
        # A re-queued trial reuses its original's folder, so training resumes from there.
        run_dir = Path(out) / "trials" / f"{retry_of if retry_of is not None else trial.number:04d}"
        try:
            score = score_fn(params, run_dir)
        except KeyboardInterrupt:
            trial.set_user_attr(FAIL_REASON, INTERRUPTED)
            raise
        except Exception as e:
            reason = f"{type(e).__name__}: {e}"
            if "out of memory" in str(e).lower():
                reason = f"out of memory: {e}"
            trial.set_user_attr(FAIL_REASON, reason[:1000])
            _release_gpu_memory()
            raise
        if not math.isfinite(score):
            trial.set_user_attr(FAIL_REASON, f"non-finite score {score}")
            raise SatposeError(f"trial {trial.number}: non-finite score {score}")
        trial.set_user_attr(SCORE, score)
        return math.log(max(score, 1e-300)) if cfg.study.log_score else score

    return objective


def _release_gpu_memory() -> None:
    import sys

    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        torch.cuda.empty_cache()


def _report(cfg: TuneConfig, write: Callable[[str], None]) -> Callable[..., None]:
    """Optuna callback: print each trial's values and the best so far (the paper's loop)."""

    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.user_attrs.get(SURPLUS):
            return
        if trial.state == TrialState.COMPLETE:
            score = trial.user_attrs[SCORE]
            line = f"trial {trial.number}: {_describe(trial.params)} -> score {score:.5g}"
        else:
            reason = trial.user_attrs.get(FAIL_REASON, trial.state.name.lower())
            line = f"trial {trial.number}: {_describe(trial.params)} -> failed ({reason})"
        try:
            best = study.best_trial
            line += f" | best so far: trial {best.number}, score {best.user_attrs[SCORE]:.5g}"
        except ValueError:
            pass
        write(line)

    return callback


def _worth_logging(record: logging.LogRecord) -> bool:
    """Whether an Optuna record says more than the study's own line about a failed
    trial: not for a SatposeError (one line, no traceback) nor the 'failed with value'
    echo; other exceptions keep their traceback."""
    exc = record.exc_info[1] if record.exc_info else None
    return not (isinstance(exc, SatposeError) or " failed with value " in record.getMessage())


@contextmanager
def _optuna_quiet() -> Iterator[None]:
    """Optuna's per-trial INFO lines and its echo of a failure the study reports off
    (the study prints its own lines), restored after: the verbosity is process-wide, so
    a library call must not leave it changed."""
    before = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    trial_log = logging.getLogger("optuna.study._optimize")
    trial_log.addFilter(_worth_logging)
    try:
        yield
    finally:
        trial_log.removeFilter(_worth_logging)
        optuna.logging.set_verbosity(before)


def open_study(cfg: TuneConfig, name: str, storage_url: str, seed: int | None = None):  # noqa: ANN201
    """Create or load the study (minimise), with this worker's sampler."""
    storage = open_storage(storage_url, cfg.study)
    seed = cfg.sampler.seed if seed is None else seed
    try:
        with _optuna_quiet():
            return optuna.create_study(
                study_name=name,
                storage=storage,
                sampler=_make_worker_sampler(cfg, seed),
                direction="minimize",
                load_if_exists=True,
            )
    except optuna.exceptions.DuplicatedStudyError:  # created by another worker meanwhile
        return optuna.load_study(
            study_name=name, storage=storage, sampler=_make_worker_sampler(cfg, seed)
        )


def run_worker(
    study: optuna.Study,
    cfg: TuneConfig,
    score_fn: ScoreFn,
    out: Path,
    n_trials: int,
    *,
    show_progress: bool = True,
) -> None:
    """Run trials until the study has ``n_trials`` finished ones (all workers together)."""
    from tqdm import tqdm

    objective = make_objective(cfg, score_fn, out, n_trials)
    bar = tqdm(total=n_trials, desc="trials", unit="trial", disable=not show_progress)
    callbacks = [_report(cfg, tqdm.write if show_progress else print)]
    try:
        with _optuna_quiet():
            while True:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    optuna.storages.fail_stale_trials(study)
                finished, running, waiting = progress(study.get_trials(deepcopy=False))
                bar.n = min(finished, n_trials)
                bar.refresh()
                if finished >= n_trials:
                    break
                if waiting > 0 or finished + running < n_trials:
                    study.optimize(objective, n_trials=1, catch=(Exception,), callbacks=callbacks)
                else:  # the last trials run elsewhere: wait for them (or for them to go stale)
                    time.sleep(cfg.study.poll_seconds)
    finally:
        bar.close()
